"""Figures drawn from recorded results. Plotting never simulates."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from limbctl.io import OutputSet  # noqa: E402

COLORS = {"flexor": "#1f77b4", "extensor": "#d62728"}


def save_figure(fig, out: OutputSet, name: str, dpi: int = 130) -> None:
    """Save ``fig`` as PNG into the output set and close it."""
    with open(out.path(name), "wb") as fh:
        fig.savefig(fh, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)


def _shade_saturation(ax, t, sat):
    if sat.any():
        ax.fill_between(t, 0, 1, where=sat, transform=ax.get_xaxis_transform(),
                        color="0.85", step="post", label="saturated", zorder=0)


def position_figure(result, joint: int = 0):
    """After the abstract's Fig. 1: joint angle vs time, with target and reference."""
    t = result.time
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    _shade_saturation(ax, t, result.saturated[:, joint])
    ax.plot(t, np.degrees(result.position[:, joint]), color="k", lw=2, label="angle q")
    ax.plot(t, np.degrees(result.q_ref[:, joint]), color="0.4", lw=1, ls="--", label="reference")
    ax.plot(t, np.degrees(result.target[:, joint]), color="tab:green", lw=1, ls=":", label="target")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("elbow flexion [deg]")
    meta = result.meta
    ax.set_title(f"Limb extension ({meta.get('plane', '')} plane)")
    ax.legend(loc="best", frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def excitation_figure(result, joint: int = 0, bursts: dict | None = None):
    """After the abstract's Fig. 2: excitations and activations of both muscles vs time.

    ``bursts``: the ``summary["bursts"]`` of a minimum-jerk run, shaded and labelled.
    """
    t = result.time
    fig, axes = plt.subplots(2, 1, figsize=(6.4, 5.2), sharex=True)
    names = result.muscle_names[2 * joint: 2 * joint + 2]
    for k, (ax, name) in enumerate(zip(axes, names)):
        m = 2 * joint + k
        base = name.split("_")[0]
        c = COLORS.get(base, None)
        _shade_saturation(ax, t, result.saturated[:, joint])
        ax.plot(t[:-1], result.excitation[:-1, m], color=c, lw=1.2, drawstyle="steps-post", label="excitation")
        ax.plot(t, result.activation[:, m], color="k", lw=1.6, ls="--", label="activation")
        if bursts:
            key = "agonist_bursts" if base == bursts["agonist"] else "antagonist_bursts"
            role = "agonist" if key == "agonist_bursts" else "antagonist"
            for i, b in enumerate(bursts[key]):
                ax.axvspan(b["onset_s"], b["offset_s"], color=c, alpha=0.15, lw=0)
                ax.annotate(f"{role} {i + 1}\n{b['onset_s']:.3f}-{b['offset_s']:.3f} s", (b["peak_s"], b["peak"]),
                            fontsize=7, ha="center", va="bottom")
        ax.set_ylabel(f"{name} [-]")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", frameon=False)
    axes[0].set_title(f"Excitations / activations ({result.meta.get('plane', '')} plane)")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def tracking_figure(result, joints=None, n_max: int = 9, min_span_deg: float = 10.0, slides=()):
    """Actual vs target angle (degrees) vs time of the named joints, or of the ``n_max``
    joints that move most. Each panel spans at least ``min_span_deg`` so that a joint
    held still does not show its rounding noise as motion. Joints named in ``slides`` are
    drawn in metres (their own units), spanning at least ``min_span_deg`` mm."""
    jn = list(result.joint_names)
    if joints is None:
        excursion = np.ptp(result.q_ref, axis=0)
        cols_i = [int(i) for i in np.argsort(-excursion)[:n_max]]
    else:
        cols_i = [i for j in joints for i in range(len(jn)) if jn[i] == j]
    # a ball joint's three columns (its rotation vector) share its name: each panel says which component
    part = {i: (f" (r_{'xyz'[i - jn.index(jn[i])]})" if jn.count(jn[i]) == 3 else "") for i in cols_i}
    n = len(cols_i)
    cols = 3
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 2.3 * rows), sharex=True, squeeze=False)
    t = result.time
    for ax, i in zip(axes.flat, cols_i):
        name = jn[i]
        scale, span = (1.0, 1e-3 * min_span_deg) if name in slides else (np.degrees(1.0), min_span_deg)
        ax.plot(t, scale * result.q_ref[:, i], color="0.5", lw=1.0, ls="--", label="reference")
        ax.plot(t, scale * result.position[:, i], color="k", lw=1.4, label="actual")
        lo, hi = ax.get_ylim()
        if hi - lo < span:
            mid = 0.5 * (hi + lo)
            ax.set_ylim(mid - 0.5 * span, mid + 0.5 * span)
        ax.set_title(f"{name} [m]" if name in slides else name + part[i], fontsize=9)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes[0, 0].legend(frameon=False, fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    for ax in axes[:, 0]:
        ax.set_ylabel("[deg]")
    fig.suptitle(f"Tracking: {result.meta.get('motion', '')}")
    fig.tight_layout()
    return fig


def excitation_heatmap(result):
    """Muscles x time heat map of the excitations."""
    fig, ax = plt.subplots(figsize=(9.0, 0.16 * len(result.muscle_names) + 1.5))
    t = result.time
    im = ax.imshow(result.excitation[:-1].T, aspect="auto", origin="upper", interpolation="nearest",
                   extent=(t[0], t[-1], len(result.muscle_names) - 0.5, -0.5), cmap="magma", vmin=0.0)
    ax.set_yticks(range(len(result.muscle_names)))
    ax.set_yticklabels(result.muscle_names, fontsize=6)
    ax.set_xlabel("time [s]")
    fig.colorbar(im, ax=ax, label="excitation [-]")
    ax.set_title(f"Excitations: {result.meta.get('motion', '')}")
    fig.tight_layout()
    return fig
