"""Figures of a whole body tracked on the ground (``limbctl track --mot``): tracking, residuals, computed
against measured ground reaction, and a heat map of muscle activations. They take arrays; plotting never
simulates."""

from __future__ import annotations

import numpy as np

from limbctl.plotting import plt


def coordinates_figure(t, names, q, q_ref, units, fell_s=None, cols: int = 4):
    """Tracked (black) against reference (grey, dashed) per coordinate: ``q``, ``q_ref`` ``(F, n)`` in the
    units ``units`` (per name: ``"deg"`` or ``"cm"``) at times ``t`` ``(F,)`` [s]; a fall marked at ``fell_s``."""
    n = len(names)
    rows = max(1, (n + cols - 1) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 2.0 * rows), sharex=True, squeeze=False)
    for i, (ax, name) in enumerate(zip(axes.flat, names)):
        ax.plot(t, q_ref[:, i], color="0.5", lw=1.0, ls="--", label="reference")
        ax.plot(t, q[:, i], color="k", lw=1.2, label="tracked")
        rms = float(np.sqrt(np.mean((q[:, i] - q_ref[:, i]) ** 2)))
        ax.set_title(f"{name} [{units[i]}]  RMS {rms:.2g}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if fell_s is not None:
            ax.axvline(fell_s, color="tab:red", lw=1)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes[0, 0].legend(frameon=False, fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]", fontsize=8)
    fig.suptitle("Tracking" + ("" if fell_s is None else f" (fell at {fell_s:.3g} s)"))
    fig.tight_layout()
    return fig


def residuals_figure(t, force, moment, body_weight_n: float, axes=("x", "y", "z"), title: str = "",
                     reference=None, frame=None):
    """The root's residual force [N] and moment [N m] ``(F, 3)`` per axis over ``t`` [s], the force's
    magnitude also as a fraction of body weight (right axis). ``reference``: ``(t, force, moment)`` in the
    world frame, drawn thin and dotted (the reference's inverse-dynamics residual), turned by ``frame``
    ``(3, 3)`` into the axes of ``force`` (``x @ frame``)."""
    fig, (a0, a1) = plt.subplots(2, 1, figsize=(7.5, 5.0), sharex=True)
    for i, a in enumerate(axes):
        a0.plot(t, force[:, i], lw=1.1, color=f"C{i}", label=f"F{a}")
        a1.plot(t, moment[:, i], lw=1.1, color=f"C{i}", label=f"M{a}")
    if reference is not None:
        tr_, fr, mr = reference
        R = np.eye(3) if frame is None else frame
        fr, mr = fr @ R, mr @ R
        for i, a in enumerate(axes):
            a0.plot(tr_, fr[:, i], lw=0.7, ls=":", color=f"C{i}", label=f"F{a} reference ID" if i == 0 else None)
            a1.plot(tr_, mr[:, i], lw=0.7, ls=":", color=f"C{i}")
    mag = np.linalg.norm(force, axis=1)
    a0.plot(t, mag, color="k", lw=0.8, ls=":", label="|F|")
    sec = a0.secondary_yaxis("right", functions=(lambda x: x / body_weight_n, lambda y: y * body_weight_n))
    sec.set_ylabel("[body weight]")
    a0.set_ylabel("residual force [N]")
    a1.set_ylabel("residual moment [N m]")
    a1.set_xlabel("time [s]")
    for a in (a0, a1):
        a.grid(alpha=0.3)
        a.legend(frameon=False, fontsize=8, ncol=4)
    fig.suptitle("Residual wrench on the root" + (f": {title}" if title else "")
                 + ("; dotted: the reference's inverse dynamics with the plates" if reference is not None else ""))
    fig.tight_layout()
    return fig


def grf_figure(t, model_force, t_plate, plate_force, forward, up, sides=("right", "left")):
    """Computed (solid) against measured (dashed) ground reaction per foot: vertical and fore-aft [N].
    ``model_force`` ``(S, F, 3)`` at ``t``, ``plate_force`` ``(S, P, 3)`` at ``t_plate``, world frame."""
    fig, axes = plt.subplots(2, len(sides), figsize=(5.0 * len(sides), 5.0), sharex=True, squeeze=False)
    for k, side in enumerate(sides):
        for r, (label, axis) in enumerate((("vertical", up), ("fore-aft", forward))):
            ax = axes[r, k]
            ax.plot(t_plate, plate_force[k] @ axis, color="0.4", ls="--", lw=1.0, label="force plate")
            ax.plot(t, model_force[k] @ axis, color="tab:blue", lw=1.2, label="computed")
            ax.set_title(f"{side}: {label} [N]", fontsize=9)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(frameon=False, fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle("Ground reaction: computed against measured")
    fig.tight_layout()
    return fig


def activation_heatmap(t, names, activation):
    """Muscles x time heat map of the activations ``(F, n)`` [-] over ``t`` [s]."""
    fig, ax = plt.subplots(figsize=(9.0, 0.13 * len(names) + 1.5))
    im = ax.imshow(np.asarray(activation).T, aspect="auto", origin="upper", interpolation="nearest",
                   extent=(t[0], t[-1], len(names) - 0.5, -0.5), cmap="magma", vmin=0.0, vmax=1.0)
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels(names, fontsize=5)
    ax.set_xlabel("time [s]")
    fig.colorbar(im, ax=ax, label="activation [-]")
    ax.set_title("Muscle activations")
    fig.tight_layout()
    return fig
