"""Rigid-body models (MJCF): the avatar and its per-joint muscle tables, and ``muscle_pair.xml``, the
smallest MuJoCo muscle model (:mod:`limbctl.loop.precompile` compiles the law on it)."""
