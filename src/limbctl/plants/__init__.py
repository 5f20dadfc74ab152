"""Plants (physics): static model descriptions apart from the state they are evaluated at -- the
paper's analytic elbow (``limb``), Hill curves and activation (``muscle``, ``activation``), the avatar's
MuJoCo body with its pairs (``skeleton``, ``hill_pairs``), any MuJoCo muscle model (``mujoco_model``: its
description; ``mujoco_terms``: the kernels the law reads it through; ``joint_plant``: its per-joint view),
and the plant protocol (``plant``)."""
