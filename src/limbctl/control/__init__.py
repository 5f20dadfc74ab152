"""Control: the allocation of a joint torque to muscles (:mod:`limbctl.control.allocation`)."""
