"""``limbctl bench``: speed against the peers a user would otherwise pick.

:mod:`~limbctl.bench.suite` runs the cases and formats the table (:func:`run`, :func:`table`),
:mod:`~limbctl.bench.allocation` times the allocation's solvers, :mod:`~limbctl.bench.control_api` the public
``MuscleLoop.control`` over the law itself.
"""

from limbctl.bench.suite import BenchConfig, run, table

__all__ = ["BenchConfig", "run", "table"]
