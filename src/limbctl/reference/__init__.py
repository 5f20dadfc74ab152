"""References: what the joints should do -- step shaping, minimum jerk and CSV trajectories (``targets``),
the pose state machine and motion files (``fsm``, ``motion``), and motion capture: BVH clips read, mapped
and retargeted onto the avatar's joint angles (``bvh_read``, ``maps``, ``retarget``, ``inverse``)."""
