"""Osu et al. 2004's question on the paper's elbow: does co-contraction reduce endpoint variability?

Osu, Kamimura, Iwasaki, Nakano, Harris, Wada & Kawato (2004, J Neurophysiol
92:1199) found that people co-contract more when more accuracy is demanded, and
argued that the higher joint impedance reduces the endpoint variability caused
by signal-dependent motor noise (Harris & Wolpert 1998), although the noise
itself grows with the activation. This study runs the paper's elbow extension
(97 -> 41 deg, a minimum-jerk move) many times at each co-contraction level,
with excitation noise of standard deviation proportional to the excitation,
and measures the endpoint standard deviation (at the end of the move) and the
metabolic cost (the time-mean of the summed squared activations).

Two controllers, on the same noise draws (common random numbers: trial ``i``
draws the same noise at every level and under both controllers):

- ``planned`` (:attr:`Linearization.PLANNED`): the muscle model is inverted
  along the planned movement, so a deviation meets the muscles' intrinsic
  impedance, which co-contraction raises; the feedback is slow (``wn`` 0.5
  rad/s), so that the impedance, not the loop, resists the noise: the premise
  of impedance control (Hogan 1984; Osu et al. 2004).
- ``measured`` (the paper's feedback linearization, same gains): the
  inversion at the measured state cancels the muscles' impedance, so
  co-contraction only adds noise.

Both controllers read the plant's activations each period (as the paper's
inversion does), so they correct activation noise within a period; the
scatter left comes from the noise the activation dynamics let through in
between. What the study finds: variability rises with co-contraction under
both, much less under ``planned``. Osu's argument (the two muscles' noises add
in quadrature, their impedances add linearly) predicts a fall, by at most
1/sqrt(2) in SD, only where the active muscles' impedance already dominates at
zero co-contraction; this elbow is then held by its inertia, its passive
stiffness and the feedback, with 3 % activation (README).

The muscles carry their short-range stiffness (Cui et al. 2008, gamma = 23.4):
the Table 1 pair's force-length slopes cancel under co-contraction (see the
README), so without it co-contraction adds damping (force-velocity) but no
stiffness.

``config()``, ``run(cfg)`` and ``plot(result, out)`` as for every experiment;
trials run on local processes or a Dask cluster (:mod:`limbctl.sweep`) with one
seed each, so results are identical whichever way they run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from limbctl.control.controller import FeedbackLinearizingController, Linearization, PIDGains, holding_activation
from limbctl.errors import LimbctlError, check_enum, check_positive
from limbctl.plants.limb import ElbowParams, ElbowPlant, GravityPlane, InertiaModel
from limbctl.plants.muscle import MuscleParams
from limbctl.simulation import SignalDependentNoise, simulate
from limbctl.sweep import Backend, run as run_sweep, task_seeds
from limbctl.reference.targets import MinimumJerk

SRS_GAMMA = 23.4
"""Short-range stiffness of the muscles here [-] (Cui et al. 2008, J Biomech 41:1945)."""


MIN_TRIALS = 3
"""Fewest trials per level [-]: with 2, every bootstrap resample with a spread is the pair itself,
so the paired CI of the SD ratios has zero width."""
NOISE_MAX = 1.0
"""Largest noise coefficient [-]: the SD equals the excitation. Beyond it more than 16 % of the
draws ``e (1 + c xi)`` fall below 0 and are clipped, and the applied noise is no longer the model's."""


@dataclass(frozen=True)
class OsuConfig:
    """The Monte Carlo.

    Attributes
    ----------
    levels : tuple of float
        Co-contraction levels [-] (activation of the less active muscle).
    trials : int
        Trials per level and controller, at least :data:`MIN_TRIALS`.
    seed : int
        Root seed; trial ``i`` gets its own spawned seed, the same at every level and for both
        controllers (common random numbers), so levels and controllers are compared on the same
        noise draws. It also seeds the bootstrap of the SD ratios.
    noise : float
        Signal-dependent noise coefficient [-] (SD per unit excitation), within (0, :data:`NOISE_MAX`].
    move_duration : float
        Minimum-jerk movement time [s] (human-like: 0.5).
    wn : float
        Feedback natural frequency [rad/s] (0.5: slow next to the 0.5 s move, see the module text).
    dt : float
        Control period [s].
    linearizations : tuple of Linearization
        The controllers to compare (the plot annotates the first's stiffness).
    """

    levels: tuple[float, ...] = (0.0, 0.025, 0.05, 0.1, 0.15, 0.2)
    trials: int = 50
    seed: int = 2004
    noise: float = 0.2
    move_duration: float = 0.5
    wn: float = 0.5
    dt: float = 1e-3
    linearizations: tuple[Linearization, ...] = (Linearization.PLANNED, Linearization.MEASURED)

    def __post_init__(self) -> None:
        if not (isinstance(self.trials, int) and self.trials >= MIN_TRIALS):
            raise LimbctlError(f"--trials must be an integer >= {MIN_TRIALS} (with 2 the paired bootstrap CI "
                               f"has zero width), got {self.trials!r}")
        if not self.levels or any(not 0 <= c <= 1 for c in self.levels):
            raise LimbctlError(f"co-contraction levels must be within [0, 1], got {self.levels!r}")
        check_positive("move_duration", self.move_duration, "s")
        if not (isinstance(self.noise, (int, float)) and 0 < self.noise <= NOISE_MAX):
            raise LimbctlError(f"--noise must be within (0, {NOISE_MAX:g}] (SD per unit excitation; beyond "
                               f"{NOISE_MAX:g} more than 16 % of the draws are clipped at 0), got {self.noise!r}")
        check_positive("wn", self.wn, "rad/s")
        if not self.linearizations:
            raise LimbctlError("linearizations must name at least one Linearization, got none")
        for i, x in enumerate(self.linearizations):
            check_enum(f"linearizations[{i}]", x, Linearization)


def config(**overrides) -> OsuConfig:
    return replace(OsuConfig(), **overrides)


def limb() -> ElbowParams:
    m = MuscleParams(short_range_stiffness=SRS_GAMMA)
    return ElbowParams.table1(GravityPlane.HORIZONTAL, InertiaModel.PARALLEL_AXIS, flexor=m, extensor=m)


def trial(task) -> tuple[float, float, float]:
    """One noisy movement: ``(endpoint [deg], cost [-], stiffness at the end [N m/rad])``."""
    linearization, level, seedseq, cfg = task
    rng = np.random.default_rng(seedseq)
    q0, q1 = math.radians(97.0), math.radians(41.0)
    plant = ElbowPlant(limb(), q0)
    plant.set_activation(holding_activation(plant, level))
    ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(cfg.wn), cfg.dt,
                                        linearization=linearization)
    ctl.cocontraction[:] = level
    res = simulate(plant, ctl, MinimumJerk(q0, q1, cfg.move_duration), cfg.move_duration, cfg.dt,
                   noise=SignalDependentNoise(cfg.noise), rng=rng)
    cost = float(np.mean(np.sum(res.activation**2, axis=1)))
    return math.degrees(res.position[-1, 0]), cost, float(plant.joint_stiffness()[0])


BOOTSTRAP = 2000
"""Resamples of the paired bootstrap of the SD ratios."""


def _stats(end: np.ndarray, cost: np.ndarray, stiff: np.ndarray, rng: np.random.Generator) -> dict:
    """Per-level endpoint SD with its exact 95 % CI, mean endpoint, cost and stiffness; rows are levels.

    ``endpoint_sd_ratio`` is each level's SD over the first level's, with a 95 % percentile CI from a
    paired bootstrap: the trials share their noise draws across levels, so they are resampled
    together (Efron & Tibshirani 1993, ch. 13). A ratio CI below 1 means variability falls. At 50
    trials its coverage is about 93 % rather than 95 % (simulated normal pairs; the review's check).
    """
    from scipy.stats import chi2

    n = end.shape[1]
    sd = end.std(axis=1, ddof=1)
    # exact CI of a normal SD: (n-1) s^2 / sigma^2 ~ chi2(n-1)
    lo = sd * np.sqrt((n - 1) / chi2.ppf(0.975, n - 1))
    hi = sd * np.sqrt((n - 1) / chi2.ppf(0.025, n - 1))
    idx = rng.integers(0, n, size=(BOOTSTRAP, n))
    boot = end[:, idx].std(axis=2, ddof=1)  # (levels, resamples)
    boot = boot[:, boot[0] > 0]  # drop the resamples of one repeated trial (no spread to divide by)
    ratio_ci = np.percentile(boot / boot[:1], [2.5, 97.5], axis=1).T
    return {"endpoints_deg": end, "endpoint_sd_deg": sd, "endpoint_sd_ci95_deg": np.stack([lo, hi], axis=1),
            "endpoint_sd_ratio": sd / sd[0], "endpoint_sd_ratio_ci95": ratio_ci,
            "endpoint_mean_deg": end.mean(axis=1), "cost_sum_sq_activation": cost.mean(axis=1),
            "stiffness_N_m_rad": stiff.mean(axis=1)}


def run(cfg: OsuConfig, backend: Backend = Backend.PROCESSES, address: str | None = None,
        progress: bool = True) -> dict:
    """All trials; returns, per controller (``result[linearization.value]``), the per-level endpoint
    SD with a 95 % confidence interval, its ratio to the first level's, the mean endpoint, costs and
    stiffness."""
    n, nl = cfg.trials, len(cfg.levels)
    seeds = task_seeds(cfg.seed, n)  # common random numbers: trial i draws the same noise everywhere
    tasks = [(lin, lvl, seeds[i], cfg) for lin in cfg.linearizations for lvl in cfg.levels for i in range(n)]
    out = np.array(run_sweep(trial, tasks, backend, address, progress, desc="osu2004"))
    result = {"levels": list(cfg.levels), "trials": n, "seed": cfg.seed, "noise": cfg.noise, "wn": cfg.wn,
              "move_duration_s": cfg.move_duration, "short_range_gamma": SRS_GAMMA,
              "linearizations": [x.value for x in cfg.linearizations]}
    streams = np.random.SeedSequence(cfg.seed).spawn(len(cfg.linearizations))  # one bootstrap stream each
    for m, lin in enumerate(cfg.linearizations):
        block = out[m * nl * n:(m + 1) * nl * n]
        result[lin.value] = _stats(*(block[:, c].reshape(nl, n) for c in range(3)),
                                   rng=np.random.default_rng(streams[m]))
    return result


def summary(result: dict) -> dict:
    """The result without the per-trial endpoints (for ``summary.json``)."""
    return {k: ({kk: vv for kk, vv in v.items() if kk != "endpoints_deg"} if isinstance(v, dict) else v)
            for k, v in result.items()}


def flat(result: dict) -> dict:
    """The result as flat arrays (``planned_endpoint_sd_deg``, ...) for ``osu2004.npz``."""
    out = {}
    for k, v in result.items():
        if isinstance(v, dict):
            out.update({f"{k}_{kk}": np.asarray(vv) for kk, vv in v.items()})
        else:
            out[k] = np.asarray(v)
    return out


_STYLE = {"planned": ("k", "o-", "planned commands: the muscles' impedance acts"),
          "measured": ("tab:blue", "^:", "feedback linearization (paper): impedance cancelled")}


def plot(result: dict, out) -> None:
    """``osu2004.png``: endpoint SD (95 % CI) of each controller and the metabolic cost vs
    co-contraction (left), and each SD relative to the first level's, with its paired bootstrap CI
    (right): below 1, variability falls."""
    import matplotlib.pyplot as plt

    from limbctl.plotting import save_figure

    x = np.asarray(result["levels"])
    fig, (ax, axr) = plt.subplots(1, 2, figsize=(11.0, 4.4), gridspec_kw={"width_ratios": [1.6, 1]})
    for lin in result["linearizations"]:
        r = result[lin]
        color, fmt, label = _STYLE[lin]
        sd, ci = r["endpoint_sd_deg"], r["endpoint_sd_ci95_deg"]
        ax.errorbar(x, sd, yerr=[sd - ci[:, 0], ci[:, 1] - sd], fmt=fmt, color=color, capsize=3,
                    label=f"endpoint SD (95 % CI), {label}")
    first = result[result["linearizations"][0]]
    top = ax.secondary_xaxis("top")
    top.set_xticks(x, [f"{k:.0f}" for k in first["stiffness_N_m_rad"]], fontsize=7)
    top.set_xlabel("joint stiffness at the end, planned [N·m/rad]", fontsize=8)
    ax.set_yscale("log")
    ax.set_xlabel("co-contraction level (activation of the less active muscle) [-]")
    ax.set_ylabel("endpoint SD at the end of the move [deg]")
    ax2 = ax.twinx()
    ax2.plot(x, first["cost_sum_sq_activation"], "s--", color="tab:red", label="cost: mean sum of a^2")
    ax2.set_ylabel("metabolic cost: mean of sum of squared activations [-]", color="tab:red")
    ax.set_title(f"Osu 2004 on the paper's elbow: {result['trials']} trials per level, noise c={result['noise']}, "
                 f"feedback wn={result['wn']} rad/s", fontsize=9, pad=28)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper left", frameon=False, fontsize=7)
    for lin in result["linearizations"]:
        r = result[lin]
        color, fmt, _ = _STYLE[lin]
        ratio, ci = r["endpoint_sd_ratio"], r["endpoint_sd_ratio_ci95"]
        axr.errorbar(x, ratio, yerr=[ratio - ci[:, 0], ci[:, 1] - ratio], fmt=fmt, color=color, capsize=3, label=lin)
    axr.axhline(1.0, color="0.5", lw=0.8)
    axr.axhline(1 / math.sqrt(2), color="tab:green", ls="--", lw=0.8,
                label="1/sqrt(2): the most Osu's argument allows")
    axr.set_yscale("log")
    axr.set_xlabel("co-contraction level [-]")
    axr.set_ylabel(f"endpoint SD / SD at co-contraction {x[0]:g} (paired 95 % CI)")
    axr.legend(loc="upper left", frameon=False, fontsize=7)
    fig.tight_layout()
    save_figure(fig, out, "osu2004.png")
