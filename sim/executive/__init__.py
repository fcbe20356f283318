"""The robot's task executive: the policy (:mod:`.loop`, :mod:`.policy`) and its Zenoh I/O (:mod:`.link`)."""
