"""The loops: the core loop (:mod:`~limbctl.loop.muscle_loop`: :class:`~limbctl.loop.muscle_loop.MuscleLoop`
over the law's kernels, :mod:`limbctl.control.law`; its record :mod:`~limbctl.loop.record`), the paper's
elbow compiled (:mod:`~limbctl.loop.elbow`), the avatar's pose FSM over the core loop
(:mod:`~limbctl.loop.skeleton`), and ahead-of-time compilation (:mod:`~limbctl.loop.precompile`)."""
