"""``limbctl serve``: the muscle-driven avatar simulated live and shown in the browser.

:mod:`~limbctl.serve.live` owns the simulation (every engine call), :mod:`~limbctl.serve.protocol`
validates the browser's messages and encodes frames, :mod:`~limbctl.serve.server` runs the
simulation thread and the HTTP/WebSocket server, ``static/`` is the page (three.js r170,
vendored, MIT), :mod:`~limbctl.cli.serve` the CLI, :mod:`~limbctl.serve.measure` the
in-browser measurement for ``limbctl bench``.
"""
