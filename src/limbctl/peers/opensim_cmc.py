"""OpenSim 4.6's Computed Muscle Control on its own example gait trial: the peer of issue 19 (item 8).

CMC (Thelen, Anderson & Delp 2003, "Generating dynamic simulations of movement using computed muscle
control", J Biomech 36:321; Thelen & Anderson 2006, J Biomech 39:1107) is what OpenSim's users run to
get muscle excitations from a motion: per 10 ms window a PD tracking law on every coordinate
(``kp``, ``kv`` of the task set), then a static optimization of the muscles' activations that meets the
desired accelerations, with residual (pelvis) and reserve actuators.

It is run here as OpenSim's best user runs it: OpenSim's own setup file of the Gait2392 pipeline
(opensim-org/opensim-models, ``Pipelines/Gait2392_Simbody/subject01_Setup_CMC.xml``), unchanged but
for its paths, which :func:`prepare` rewrites to a temporary copy of the inputs (the adjusted model,
the actuators, tasks, control constraints, external loads with their data file, RRA's kinematics),
and its results directory, a temporary one. :func:`run_cmc` times ``CMCTool.run`` (wall clock and
process CPU, in this process) and reads what CMC wrote: the position errors (``*_pErr.sto``: RMS per
coordinate, in degrees for rotations and centimetres for translations) and the residuals
(``*_Actuation_force.sto``: mean, RMS and peak of FX, FY, FZ [N] and MX, MY, MZ [N m]).
:func:`compare_reference` sets them beside OpenSim's reference results of the same trial
(``OutputReference/ResultsCMC``), over the same window. :func:`forward_floor` is the engine's floor:
``opensim.Manager`` integrating the same model (muscles, the CMC actuators, the force plates) over
the same span with no controller at all.

The pipeline's files are not shipped with limbctl: give the folder of a checkout of opensim-models
(``git clone https://github.com/opensim-org/opensim-models``, then ``Pipelines/Gait2392_Simbody``;
the OpenSim application installs the same folder under its ``Models``/``Pipelines`` resources).
:func:`gait2392` finds the files there, with the two that the pipeline's earlier steps write
(RRA's adjusted model and kinematics) where opensim-models keeps them.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from limbctl.errors import LimbctlError

RESIDUALS = ("FX", "FY", "FZ", "MX", "MY", "MZ")
"""The residual actuators of OpenSim's gait pipelines (``gait2392_CMC_Actuators.xml``): forces [N] at
the pelvis's centre of mass along ground's axes, then moments [N m] about them."""

REFERENCE_WINDOW = (0.5, 1.98)
"""The span of OpenSim's reference CMC results of the Gait2392 trial
(``OutputReference/ResultsCMC/subject01_walk1_pErr.sto``) [s]; the setup asks 0.5-2.0 s and CMC
stops at its last whole 10 ms window before the kinematics end."""

FILE_ELEMENTS = ("model_file", "desired_kinematics_file", "task_set_file", "constraints_file",
                 "external_loads_file", "rra_controls_file", "desired_points_file")
"""The elements of a CMCTool setup that name one input file each (``force_set_files`` names several)."""


@dataclass(frozen=True)
class CMCPipeline:
    """An OpenSim CMC setup and where its inputs are.

    Attributes
    ----------
    setup : Path
        The CMCTool setup file (OpenSim's own, e.g. ``subject01_Setup_CMC.xml``).
    relocate : dict of str to Path
        Files of the setup found elsewhere than its text says, by setup element (e.g. ``model_file``:
        the pipeline's RRA step writes the adjusted model, which opensim-models keeps in
        ``OutputReference/``); the others are read relative to the setup's folder, as OpenSim does.
    reference : Path or None
        OpenSim's reference results of this setup (the folder of ``*_pErr.sto``,
        ``*_avgResiduals.txt``), for :func:`compare_reference`.
    """

    setup: Path
    relocate: dict = field(default_factory=dict)
    reference: Path | None = None
    kinematics_in_degrees: bool = False
    """The desired kinematics file holds degrees although its header says ``inDegrees=no``: OpenSim
    3's RRA wrote its ``*_Kinematics_q.sto`` so (and OpenSim 3's CMC converted it regardless), while
    OpenSim 4's ``Storage`` believes the header, and its CMC then tracks 19 rad of hip flexion.
    :func:`prepare` sets the copy's header to ``inDegrees=yes``: the file that OpenSim 4.6's own RRA
    writes for the same trial."""


def gait2392(folder: str | os.PathLike) -> CMCPipeline:
    """OpenSim's Gait2392 pipeline in ``folder`` (opensim-models' ``Pipelines/Gait2392_Simbody``).

    Raises :class:`LimbctlError` naming the first file missing.
    """
    root = Path(folder)
    if not root.is_dir():
        raise LimbctlError(f"CMC pipeline: {str(root)!r} is not a folder; give opensim-models' "
                           "Pipelines/Gait2392_Simbody")
    need = {"setup": root / "subject01_Setup_CMC.xml",
            "model_file": root / "OutputReference" / "subject01_simbody_adjusted.osim",
            "desired_kinematics_file": root / "subject01_walk1_RRA_Kinematics_q.sto"}
    for what, path in need.items():
        if not path.is_file():
            raise LimbctlError(f"CMC pipeline: {str(path)!r} not found ({what}); give opensim-models' "
                               "Pipelines/Gait2392_Simbody")
    ref = root / "OutputReference" / "ResultsCMC"
    # opensim-models keeps the kinematics of OpenSim 3's RRA (degrees under "inDegrees=no")
    return CMCPipeline(setup=need["setup"], relocate={k: need[k] for k in ("model_file", "desired_kinematics_file")},
                       reference=ref if ref.is_dir() else None,
                       kinematics_in_degrees=_header_says_radians_but_holds_degrees(need["desired_kinematics_file"]))


def _header_says_radians_but_holds_degrees(path: Path) -> bool:
    """``inDegrees=no`` over rotations no joint reaches in radians (any |value| > 2 pi), which is how
    OpenSim 3's RRA wrote degrees; the translations (OpenSim's gait models' pelvis_t*) are left out."""
    labels, data, in_deg = read_storage(path)
    if in_deg:
        return False
    rot = [i for i, n in enumerate(labels) if i > 0 and not n.startswith("pelvis_t")]
    return bool(rot) and float(np.max(np.abs(data[:, rot]))) > 2 * math.pi


def _text(node: ET.Element, tag: str) -> str:
    e = node.find(tag)
    return (e.text or "").strip() if e is not None else ""


def prepare(pipeline: CMCPipeline, work: str | os.PathLike, t0: float | None = None,
            t1: float | None = None) -> Path:
    """Copy ``pipeline``'s inputs into ``work`` and write its setup there with the paths rewritten.

    Each input file is copied flat into ``work`` (the external loads with their data file) and named
    by its base name in the setup; the results go to ``work/results``. ``t0``, ``t1`` [s] replace the
    setup's initial and final times when given. Nothing else of OpenSim's setup changes.

    Returns the path of the rewritten setup.
    """
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    tree = ET.parse(pipeline.setup)
    tool = tree.getroot().find("CMCTool")
    if tool is None:
        raise LimbctlError(f"CMC pipeline: {str(pipeline.setup)!r} has no <CMCTool>")
    base = pipeline.setup.parent

    def bring(src: Path) -> str:
        if not src.is_file():
            raise LimbctlError(f"CMC pipeline: {str(src)!r} not found (named by {pipeline.setup.name})")
        shutil.copyfile(src, work / src.name)
        return src.name

    for tag in FILE_ELEMENTS:
        e = tool.find(tag)
        if e is None or not (e.text or "").strip():
            continue
        src = Path(pipeline.relocate.get(tag, base / e.text.strip()))
        e.text = bring(src)
        if tag == "desired_kinematics_file" and pipeline.kinematics_in_degrees:
            _mark_degrees(work / src.name)
        if tag == "external_loads_file":  # its data file is named relative to it
            loads = ET.parse(src)
            d = loads.getroot().find(".//datafile")
            if d is not None and (d.text or "").strip():
                d.text = bring(src.parent / d.text.strip())
            loads.write(work / src.name, encoding="UTF-8", xml_declaration=True)
    e = tool.find("force_set_files")
    if e is not None and (e.text or "").strip():
        e.text = " ".join(bring(Path(pipeline.relocate.get(f, base / f))) for f in e.text.split())
    for tag, value in (("results_directory", "results"), ("initial_time", t0), ("final_time", t1)):
        if value is not None:
            node = tool.find(tag)
            if node is None:
                node = ET.SubElement(tool, tag)
            node.text = value if isinstance(value, str) else repr(float(value))
    out = work / "setup_CMC.xml"
    tree.write(out, encoding="UTF-8", xml_declaration=True)
    return out


def _mark_degrees(path: Path) -> None:
    """Set a storage file's header to ``inDegrees=yes`` (see :attr:`CMCPipeline.kinematics_in_degrees`)."""
    text = path.read_text()
    head, sep, body = text.partition("endheader")
    path.write_text(head.replace("inDegrees=no", "inDegrees=yes") + sep + body)


def read_storage(path: str | os.PathLike) -> tuple[list[str], np.ndarray, bool]:
    """An OpenSim Storage/motion file: (column labels, data (n_rows, n_columns), in degrees).

    Reads the header to ``endheader``, then the tab-separated labels and rows (the format OpenSim's
    ``Storage`` and ``TimeSeriesTable`` write).
    """
    with open(path) as fh:
        lines = fh.read().splitlines()
    in_degrees = False
    for i, line in enumerate(lines):
        s = line.strip()
        if s.lower().startswith("indegrees"):
            in_degrees = s.split("=", 1)[1].strip().lower() == "yes"
        if s == "endheader":
            break
    else:
        raise LimbctlError(f"{str(path)!r}: no 'endheader' line (not an OpenSim storage file)")
    labels = lines[i + 1].split("\t")
    rows = [r for r in lines[i + 2:] if r.strip()]
    data = np.array([[float(x) for x in r.split()] for r in rows], dtype=float).reshape(len(rows), -1)
    return [s.strip() for s in labels], data, in_degrees


def read_avg_residuals(path: str | os.PathLike) -> dict[str, float]:
    """CMC's ``*_avgResiduals.txt``: ``{"FX": mean [N], ..., "MZ": mean [N m]}``."""
    out = {}
    with open(path) as fh:
        for line in fh:
            if "average" in line and "=" in line:
                name, value = line.split("=", 1)
                out[name.split()[0]] = float(value)
    return out


NOT_LEG = ("mtp", "lumbar", "pelvis")
"""Coordinates left out of :func:`worst_leg`: the toes (CMC's reference tracks mtp to 5 deg RMS only,
the pipeline's tasks weighting it low) and the trunk and pelvis, which are not leg joints."""


def worst_leg(rms_error_deg: dict) -> tuple[str, float]:
    """The worst RMS error [deg] over the rotational coordinates naming none of :data:`NOT_LEG`:
    (name, value), or ("", nan) when there is none."""
    items = [(k, v) for k, v in rms_error_deg.items() if not any(x in k for x in NOT_LEG)]
    return max(items, key=lambda kv: kv[1]) if items else ("", float("nan"))


@dataclass(frozen=True)
class CMCFigures:
    """What a CMC run achieved over its window: tracking errors and residuals.

    Attributes
    ----------
    window_s : tuple of float
        The span the figures cover [s].
    rms_error_deg : dict
        RMS position error per rotational coordinate [deg] (CMC's ``pErr``: desired minus reached).
    rms_error_cm : dict
        RMS position error per translational coordinate [cm].
    residual_mean, residual_rms, residual_peak : dict
        Mean, RMS and peak |value| of each residual actuator's force [N] (FX, FY, FZ) or moment [N m]
        (MX, MY, MZ), from ``*_Actuation_force.sto``; empty when the run wrote none.
    """

    window_s: tuple
    rms_error_deg: dict
    rms_error_cm: dict
    residual_mean: dict = field(default_factory=dict)
    residual_rms: dict = field(default_factory=dict)
    residual_peak: dict = field(default_factory=dict)

    def worst_leg_error_deg(self) -> tuple[str, float]:
        """:func:`worst_leg` of these errors."""
        return worst_leg(self.rms_error_deg)

    def residual(self) -> dict:
        """The residuals in the shape of issue 19's ``summary.json``: ``{"force_N": {"peak": {"x": ..},
        "rms": .., "mean": ..}, "moment_Nm": ...}`` (OpenSim's X, Y, Z: ground's axes, Y up)."""
        out = {}
        for key, names in (("force_N", ("FX", "FY", "FZ")), ("moment_Nm", ("MX", "MY", "MZ"))):
            if all(n in self.residual_mean for n in names):
                out[key] = {stat: {n[1].lower(): src[n] for n in names}
                            for stat, src in (("peak", self.residual_peak), ("rms", self.residual_rms),
                                              ("mean", self.residual_mean))}
        return out

    def as_dict(self) -> dict:
        return {"window_s": list(self.window_s), "rms_error_deg": self.rms_error_deg,
                "rms_error_cm": self.rms_error_cm, "residual_mean": self.residual_mean,
                "residual_rms": self.residual_rms, "residual_peak": self.residual_peak,
                "residual": self.residual()}


def figures(perr: str | os.PathLike, actuation_force: str | os.PathLike | None, translational: set[str],
            window: tuple[float, float] | None = None) -> CMCFigures:
    """:class:`CMCFigures` from CMC's position-error file and actuator forces, over ``window`` [s]
    (the whole files when None). ``translational``: the coordinates whose errors are lengths [m]."""
    labels, data, in_deg = read_storage(perr)
    t = data[:, 0]
    lo, hi = (t[0], t[-1]) if window is None else window
    keep = (t >= lo - 1e-9) & (t <= hi + 1e-9)
    if not keep.any():
        raise LimbctlError(f"{str(perr)!r}: no rows in {lo:g}-{hi:g} s")
    rms = np.sqrt(np.mean(data[keep, 1:] ** 2, axis=0))
    deg, cm = {}, {}
    for name, r in zip(labels[1:], rms):
        if name in translational:
            cm[name] = float(100.0 * r)
        else:
            deg[name] = float(r if in_deg else math.degrees(r))
    mean, rmsr, peak = {}, {}, {}
    if actuation_force is not None and os.path.exists(actuation_force):
        alabels, adata, _ = read_storage(actuation_force)
        ta = adata[:, 0]
        ka = (ta >= lo - 1e-9) & (ta <= hi + 1e-9)
        for name in RESIDUALS:
            if name in alabels:
                v = adata[ka, alabels.index(name)]
                mean[name], rmsr[name], peak[name] = (float(np.mean(v)), float(np.sqrt(np.mean(v ** 2))),
                                                      float(np.max(np.abs(v))))
    return CMCFigures((float(t[keep][0]), float(t[keep][-1])), deg, cm, mean, rmsr, peak)


def translational_coordinates(model_path: str | os.PathLike) -> set[str]:
    """The names of ``model_path``'s translational coordinates: ``Coordinate.getMotionType`` says
    Translational, or Coupled (a ``CustomJoint``'s functions, Gait2392's pelvis) while the coordinate
    drives only translation axes of its joint's ``SpatialTransform`` (the knee's drives a rotation too)."""
    import opensim as osim

    model = osim.Model(str(model_path))
    cs = model.getCoordinateSet()
    drives: dict[str, set[str]] = {}
    js = model.getJointSet()
    for j in range(js.getSize()):
        cj = osim.CustomJoint.safeDownCast(js.get(j))
        if cj is None:
            continue
        st = cj.getSpatialTransform()
        for i in range(6):
            names = st.getTransformAxis(i).getCoordinateNamesInArray()
            for k in range(names.getSize()):
                drives.setdefault(names.get(k), set()).add("rotation" if i < 3 else "translation")
    out = set()
    for i in range(cs.getSize()):
        c = cs.get(i)
        kind = c.getMotionType()
        if kind == osim.Coordinate.Translational or (
                kind == osim.Coordinate.Coupled and drives.get(c.getName()) == {"translation"}):
            out.add(c.getName())
    return out


@dataclass(frozen=True)
class CMCRun:
    """One timed CMC run (:func:`run_cmc`).

    Attributes
    ----------
    ok : bool
        ``CMCTool.run``'s return value.
    t0, t1 : float
        The span CMC simulated [s]: the setup's initial time (CMC's first 30 ms compute the muscles'
        initial states) to the last time of its position errors.
    wall_s : float
        Wall-clock time of ``CMCTool.run`` [s] (the tool's construction, which reads the setup and the
        model, is ``load_s`` apart).
    cpu_s : float
        Process CPU time over the same call [s] (on a shared machine, the wall time counts the others').
    load_s : float
        Wall-clock time of ``CMCTool(setup)`` [s].
    figures : CMCFigures
        Position errors and residuals over the whole run.
    results : Path or None
        The folder CMC wrote (None once a temporary one is removed).
    """

    ok: bool
    t0: float
    t1: float
    wall_s: float
    cpu_s: float
    load_s: float
    figures: CMCFigures
    results: Path | None = None

    @property
    def simulated_s(self) -> float:
        return self.t1 - self.t0

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall second [-] (CMC is far below 1)."""
        return self.simulated_s / self.wall_s

    def as_dict(self) -> dict:
        return {"ok": self.ok, "t0_s": self.t0, "t1_s": self.t1, "simulated_s": self.simulated_s,
                "wall_s": self.wall_s, "cpu_s": self.cpu_s, "load_s": self.load_s,
                "real_time_factor": self.real_time_factor, **self.figures.as_dict()}


def run_cmc(pipeline: CMCPipeline, t0: float | None = None, t1: float | None = None,
            keep: str | os.PathLike | None = None, log_level: str = "Warn") -> CMCRun:
    """Run CMC as ``pipeline``'s setup says (over ``t0``-``t1`` [s] when given), timed, and read it.

    The inputs are copied and the results written to a temporary folder (:func:`prepare`), removed
    after unless ``keep`` names a folder to use instead. OpenSim logs at ``log_level`` ("Info" is its
    own default) to the console.
    """
    import opensim as osim

    tmp = None if keep is not None else tempfile.mkdtemp(prefix="limbctl-cmc-")
    work = Path(keep if keep is not None else tmp)
    try:
        setup = prepare(pipeline, work, t0, t1)
        osim.Logger.removeFileSink()  # OpenSim's default sink writes opensim.log in the working folder
        osim.Logger.setLevelString(log_level)
        ta = time.perf_counter()
        tool = osim.CMCTool(str(setup))
        tb = time.perf_counter()
        c0 = time.process_time()
        ok = bool(tool.run())
        wall, cpu = time.perf_counter() - tb, time.process_time() - c0
        name = tool.getName()
        res = work / "results"
        perr = res / f"{name}_pErr.sto"
        if not perr.exists():
            raise LimbctlError(f"CMC wrote no position errors ({perr.name}): it failed (ok={ok}); see its log")
        model_file = _text(ET.parse(setup).getroot().find("CMCTool"), "model_file")
        fig = figures(perr, res / f"{name}_Actuation_force.sto", translational_coordinates(work / model_file))
        # the span from pErr (its first row is the initial time; CMC's states file starts after its
        # 30 ms of initial-state computation, and OpenSim 4.6 writes that file's header malformed)
        return CMCRun(ok, fig.window_s[0], fig.window_s[1], wall, cpu, tb - ta, fig,
                      res if keep is not None else None)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def compare_reference(run: CMCRun, pipeline: CMCPipeline, results: str | os.PathLike | None = None) -> dict:
    """``run``'s figures beside OpenSim's reference results of the same setup, over their common span.

    ``results``: the folder ``run`` wrote (its figures are recomputed over the common span); when None,
    ``run.figures`` are compared as they are. Returns a dict with ``window_s``, ``limbctl_run`` and
    ``reference`` (:meth:`CMCFigures.as_dict`), the reference's own ``avgResiduals``, and per rotational
    coordinate the difference of RMS errors [deg].
    """
    if pipeline.reference is None:
        raise LimbctlError("CMC pipeline: no reference results folder (OutputReference/ResultsCMC)")
    ref_perr = sorted(Path(pipeline.reference).glob("*_pErr.sto"))
    if not ref_perr:
        raise LimbctlError(f"CMC pipeline: no *_pErr.sto in {str(pipeline.reference)!r}")
    _, rdata, _ = read_storage(ref_perr[0])
    window = (max(run.figures.window_s[0], rdata[0, 0]), min(run.figures.window_s[1], rdata[-1, 0]))
    trans = set(run.figures.rms_error_cm)
    ref_force = ref_perr[0].with_name(ref_perr[0].name.replace("_pErr.sto", "_Actuation_force.sto"))
    ref = figures(ref_perr[0], ref_force if ref_force.exists() else None, trans, window)
    mine = run.figures
    if results is not None:
        r = Path(results)
        p = sorted(r.glob("*_pErr.sto"))[0]
        mine = figures(p, p.with_name(p.name.replace("_pErr.sto", "_Actuation_force.sto")), trans, window)
    avg = sorted(Path(pipeline.reference).glob("*_avgResiduals.txt"))
    return {"window_s": list(window), "run": mine.as_dict(), "reference": ref.as_dict(),
            "reference_avg_residuals": read_avg_residuals(avg[0]) if avg else {},
            "rms_error_deg_minus_reference": {k: v - ref.rms_error_deg[k] for k, v in mine.rms_error_deg.items()
                                               if k in ref.rms_error_deg}}


@dataclass(frozen=True)
class FloorRun:
    """The engine alone (:func:`forward_floor`).

    Attributes
    ----------
    simulated_s : float
        Span integrated [s].
    wall_s : float
        Wall-clock time of ``Manager.integrate`` [s].
    cpu_s : float
        Process CPU time of the same call [s].
    steps : int
        Integrator steps taken.
    integrator : str
        OpenSim's integrator and its accuracy.
    """

    simulated_s: float
    wall_s: float
    cpu_s: float
    steps: int
    integrator: str

    @property
    def real_time_factor(self) -> float:
        return self.simulated_s / self.wall_s

    def as_dict(self) -> dict:
        return {"simulated_s": self.simulated_s, "wall_s": self.wall_s, "cpu_s": self.cpu_s, "steps": self.steps,
                "integrator": self.integrator, "real_time_factor": self.real_time_factor}


def forward_floor(pipeline: CMCPipeline, duration: float | None = None, t0: float | None = None) -> FloorRun:
    """``opensim.Manager`` integrating the setup's model over ``duration`` [s] with no controller.

    The model is the setup's, with its ``force_set_files`` appended (the residual and reserve
    actuators) and its external loads (the force plates), posed at the desired kinematics' frame at
    ``t0`` (default: the setup's initial time), every control zero (the muscles at their minimum
    excitation), the muscles' fibres at equilibrium; integrated with the setup's integrator accuracy
    and step bounds by Runge-Kutta-Merson (CMC's). ``duration`` defaults to the setup's span.
    It is what the engine costs with nothing deciding the controls: the floor under any controller
    on this model, over a short span only: the body falls (there is no ground in the model, only the
    plates' forces, and the muscles are unexcited), and a falling, overstretched body is stiff (on
    Gait2392: 420 steps over the first 0.05 s, 10,891 over 0.2 s).
    """
    import opensim as osim

    tmp = tempfile.mkdtemp(prefix="limbctl-cmcfloor-")
    try:
        setup = prepare(pipeline, tmp)
        tool = ET.parse(setup).getroot().find("CMCTool")
        ti = float(_text(tool, "initial_time")) if t0 is None else float(t0)
        span = float(_text(tool, "final_time")) - ti if duration is None else float(duration)
        model = osim.Model(str(Path(tmp) / _text(tool, "model_file")))
        for f in _text(tool, "force_set_files").split():
            fs = osim.ForceSet(str(Path(tmp) / f), True)
            for i in range(fs.getSize()):
                model.addForce(fs.get(i).clone())
        loads = _text(tool, "external_loads_file")
        if loads:
            model.addModelComponent(osim.ExternalLoads(str(Path(tmp) / loads), True))
        state = model.initSystem()
        labels, q, in_deg = read_storage(Path(tmp) / _text(tool, "desired_kinematics_file"))
        trans = translational_coordinates(Path(tmp) / _text(tool, "model_file"))
        row = q[int(np.argmin(np.abs(q[:, 0] - ti)))]
        cs = model.getCoordinateSet()
        for i in range(cs.getSize()):
            c = cs.get(i)
            if c.getName() in labels:
                v = row[labels.index(c.getName())]
                rot = c.getName() not in trans
                c.setValue(state, math.radians(v) if (in_deg and rot) else v, False)
        model.assemble(state)
        model.equilibrateMuscles(state)
        state.setTime(ti)
        accuracy = float(_text(tool, "integrator_error_tolerance") or 1e-5)
        manager = osim.Manager(model)
        manager.setIntegratorMethod(osim.Manager.IntegratorMethod_RungeKuttaMerson)
        manager.setIntegratorAccuracy(accuracy)
        if _text(tool, "maximum_integrator_step_size"):
            manager.setIntegratorMaximumStepSize(float(_text(tool, "maximum_integrator_step_size")))
        if _text(tool, "minimum_integrator_step_size"):
            manager.setIntegratorMinimumStepSize(float(_text(tool, "minimum_integrator_step_size")))
        manager.initialize(state)
        t = time.perf_counter()
        c0 = time.process_time()
        manager.integrate(ti + span)
        wall, cpu = time.perf_counter() - t, time.process_time() - c0
        steps = manager.getStateStorage().getSize()
        return FloorRun(span, wall, cpu, int(steps), f"RungeKuttaMerson, accuracy {accuracy:g}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def cmc_figures(folder: str | os.PathLike, t0: float | None = None, t1: float | None = None) -> dict:
    """The hook for limbctl's own track of the Gait2392 walk: CMC's run on ``folder``
    (opensim-models' ``Pipelines/Gait2392_Simbody``), timed, with its errors and residuals beside
    OpenSim's reference results. Returns ``{"run": CMCRun.as_dict(), "comparison": ...}``."""
    p = gait2392(folder)
    with tempfile.TemporaryDirectory(prefix="limbctl-cmc-") as work:
        r = run_cmc(p, t0, t1, keep=work)
        comp = compare_reference(r, p, r.results) if p.reference is not None else None
    return {"run": r.as_dict(), "comparison": comp}
