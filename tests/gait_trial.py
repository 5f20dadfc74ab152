"""Where the tests find OpenSim's example walking trial (Gait2392, subject01 walk1; provenance in its README).

The trial is not committed here (it is OpenSim's, fetched into the project's shared data, not ours to
ship): ``$LIMBCTL_GAIT2392_DIR`` if set, else ``../shared/data/opensim_gait2392_walk`` beside the
checkout, else ``/work/shared/data/opensim_gait2392_walk``. Without it the tests that read it are
skipped, with that reason.
"""

import os
from pathlib import Path

_CANDIDATES = [Path(os.environ["LIMBCTL_GAIT2392_DIR"])] if os.environ.get("LIMBCTL_GAIT2392_DIR") else []
_CANDIDATES += [Path(__file__).resolve().parents[2] / "shared" / "data" / "opensim_gait2392_walk",
                Path("/work/shared/data/opensim_gait2392_walk")]
DATA = next((p for p in _CANDIDATES if (p / "subject01_walk1_ik.mot").is_file()), _CANDIDATES[-1])
IK, GRF, LOADS = DATA / "subject01_walk1_ik.mot", DATA / "subject01_walk1_grf.mot", DATA / "subject01_walk1_grf.xml"
MISSING = f"OpenSim's example trial is not on this machine (looked in {', '.join(map(str, _CANDIDATES))})"
