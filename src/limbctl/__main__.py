"""``python -m limbctl`` and the ``limbctl`` console script: the ``limbctl`` command (:mod:`limbctl.cli`).

:func:`entry` imports the command inside a guard: a Ctrl-C while numpy, Numba and MuJoCo load (the
first few tenths of a second, before :func:`limbctl.cli.main` has its own handling) is one line
and exit status 130 too, not Python's traceback. ``import limbctl`` itself loads none of them.
"""

import sys


def entry() -> int:
    """Run the ``limbctl`` command on ``sys.argv``; its exit status."""
    from limbctl import interrupts

    try:
        from limbctl.cli import main
    except KeyboardInterrupt:
        interrupts.handled()
        print("limbctl: interrupted; nothing written", file=sys.stderr)
        return 130
    return main()


if __name__ == "__main__":
    sys.exit(entry())
