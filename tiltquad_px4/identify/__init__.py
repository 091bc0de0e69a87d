"""System identification from flight logs: actuator lags, thrust map, control effectiveness
(the rows of Bv, section 2.8), inertia and KQ, written back as a vehicle file; and the
replay of a log through the model that says how far the model can be trusted."""

__all__: list[str] = []
