"""Control: the feedback-linearizing law (``law``: ``MuscleLoop``; ``controller``: the pair law and the
PID), and the allocation of joint torques to muscles (``allocation``, ``qp``)."""
