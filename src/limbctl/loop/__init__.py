"""The loops: the paper's elbow compiled (:mod:`~limbctl.loop.elbow`), the avatar's pose FSM over the core
loop (:mod:`~limbctl.loop.skeleton`; the core loop itself is :class:`limbctl.control.law.MuscleLoop`), and
ahead-of-time compilation (:mod:`~limbctl.loop.precompile`)."""
