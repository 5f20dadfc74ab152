"""Data shipped with limbctl: OpenSim's example walking trial (Gait2392 pipeline, subject01, walk1).

:data:`GAIT2392_WALK` is its folder (provenance and contents in its ``README.md``): the inverse
kinematics (``subject01_walk1_ik.mot``), the force plates (``subject01_walk1_grf.mot``), OpenSim's
ExternalLoads (``subject01_walk1_grf.xml``) and OpenSim's own CMC and RRA results on the trial, the
figures ``limbctl track --mot`` is measured against. Copied unchanged from opensim-org/opensim-models
(``Pipelines/Gait2392_Simbody``), distributed with the OpenSim application (Apache 2.0).
"""

from __future__ import annotations

from pathlib import Path

GAIT2392_WALK = Path(__file__).parent / "gait2392_walk"
"""OpenSim's example walk: ``GAIT2392_WALK / "subject01_walk1_ik.mot"`` and the rest (see its README)."""
