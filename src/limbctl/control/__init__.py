"""Control: the feedback-linearizing law (``law``: the compiled period kernels; ``controller``: the pair law
and the PID), and the allocation of joint torques to muscles (``allocation``, ``qp``)."""
