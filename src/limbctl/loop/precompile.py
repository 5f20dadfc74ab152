"""``limbctl precompile``: compile every Numba kernel the demo's runs use, ahead."""

from __future__ import annotations


def precompile(log=print) -> float:
    """Compile every Numba kernel the demo's runs use, ahead, and return the seconds it took.

    Numba compiles each kernel on its first call and caches it under ``__pycache__``; on a
    fresh install that first call costs seconds, which a first run would otherwise spend
    inside its own timing. This runs each demo task for two control periods (the elbow's
    Python-stepped loop and stiffness kernels, the minimum-jerk reference, the avatar's
    compiled loop) with a progress line per step, so later runs only load the cache.
    """
    import time

    from limbctl.experiments import avatar_motion as am
    from limbctl.experiments import elbow_extension as ex
    from limbctl.reference.targets import ReferenceMode

    steps = [
        ("the elbow (reproduce, simulate)", lambda: ex.run(ex.config(duration=0.002), warm_up=False)),
        ("the minimum-jerk reference (experiment velocity)",
         lambda: ex.run(ex.config(duration=0.002, reference=ReferenceMode.MINJERK, move_duration=0.5), warm_up=False)),
        ("the avatar's compiled loop (animate)", lambda: am.run(am.config(motion="throw", duration=0.002),
                                                               warm_up=False)),
    ]
    t_all = time.perf_counter()
    for i, (what, fn) in enumerate(steps, 1):
        t0 = time.perf_counter()
        log(f"precompile {i}/{len(steps)}: {what} ...")
        fn()
        log(f"precompile {i}/{len(steps)}: done in {time.perf_counter() - t0:.1f} s")
    total = time.perf_counter() - t_all
    log(f"precompile: kernels compiled (or already cached) in {total:.1f} s; later runs load them from the cache")
    return total
