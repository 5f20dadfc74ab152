"""Desired velocity: the triphasic pattern of human-like point-to-point moves.

The paper's move was faster than the recorded ones and the flexor only braked;
it names the desired velocity as a missing control variable. Here the limb
tracks a minimum-jerk trajectory (Flash & Hogan 1985), velocity and
acceleration fed forward, for human-like movement times of 0.3-0.6 s over the
56 deg extension, and the bursts of each muscle are detected
(:func:`limbctl.metrics.bursts`): agonist burst, antagonist braking burst,
second agonist burst (the triphasic pattern of Osu et al. 2004 and earlier
EMG studies). The forearm's inertia about the elbow (parallel-axis, 0.054 kg
m^2) is used: with Table 1's 0.013 the braking needs so little torque that the
antagonist stays silent for moves slower than 0.3 s.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from limbctl.experiments import elbow_extension as ex
from limbctl.plants.limb import InertiaModel
from limbctl.reference.targets import ReferenceMode


@dataclass(frozen=True)
class VelocityConfig:
    """Movement times [s] to run, and the base task."""

    move_durations: tuple[float, ...] = (0.3, 0.4, 0.5, 0.6)
    duration: float = 1.0


def config(**overrides) -> VelocityConfig:
    return replace(VelocityConfig(), **overrides)


def run(cfg: VelocityConfig) -> list[tuple[float, object, dict]]:
    """``[(move_duration, SimResult, summary)]`` for each movement time."""
    out = []
    for T in cfg.move_durations:
        c = ex.config(reference=ReferenceMode.MINJERK, move_duration=T, duration=cfg.duration,
                      inertia=InertiaModel.PARALLEL_AXIS)
        res = ex.run(c)
        out.append((T, res, ex.summarize(res)))
    return out


def plot(results, out) -> None:
    """``velocity_bursts.png``: excitations of both muscles per movement time, bursts shaded."""
    import matplotlib.pyplot as plt

    from limbctl.plotting import COLORS, save_figure

    fig, axes = plt.subplots(2, len(results), figsize=(3.2 * len(results), 4.8), sharex=True, squeeze=False)
    for col, (T, res, s) in enumerate(results):
        b = s["bursts"]
        for row, name in enumerate(("extensor", "flexor")):
            ax = axes[row, col]
            m = 1 if name == "extensor" else 0
            ax.plot(res.time[:-1], res.excitation[:-1, m], color=COLORS[name], lw=1.2)
            key = "agonist_bursts" if name == b["agonist"] else "antagonist_bursts"
            for i, bu in enumerate(b[key]):
                ax.axvspan(bu["onset_s"], bu["offset_s"], color=COLORS[name], alpha=0.15, lw=0)
                ax.annotate(f"{bu['onset_s']:.2f}-{bu['offset_s']:.2f}", (bu["peak_s"], bu["peak"]), fontsize=6,
                            ha="center", va="bottom")
            ax.axvline(T, color="0.5", lw=0.8, ls=":")
            ax.set_xlim(0, T + 0.2)
            if col == 0:
                ax.set_ylabel(f"{name} excitation [-]")
            if row == 0:
                ax.set_title(f"move {T:.1f} s{' (triphasic)' if b['triphasic'] else ''}", fontsize=9)
            else:
                ax.set_xlabel("time [s]")
    fig.suptitle("Minimum-jerk extension 97 -> 41 deg: agonist / antagonist / agonist bursts")
    fig.tight_layout()
    save_figure(fig, out, "velocity_bursts.png")


def summary(results) -> dict:
    """Burst timings and tracking error per movement time."""
    return {f"{T:g}": {"bursts": s["bursts"], "rms_tracking_error_deg": s["rms_tracking_error_deg"],
                       "saturated_fraction": s["saturated_fraction"]} for T, _, s in results}
