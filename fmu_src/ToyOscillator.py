"""Toy FMU used only by tests/test_fmu_support.py: a damped mass-spring.

m x'' = F - k x - c x'; integrated with fixed-substep RK4.
"""
import numpy as np

from fmu_support import DefaultExperiment, Facade, FmuError


class ToyOscillator(Facade):
    description = "Damped mass-spring oscillator (test model of fmu_support)"
    author = "compressor_dynamics team"
    version = "0.1"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.0, step_size=1e-2)
    max_substep = 1e-3  # s; keeps RK4 accurate for the default parameters

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = self.declare
        d("mass", "parameter", 1.0, "kg", "Moving mass", min=0.0, strict=True)
        d("stiffness", "parameter", 100.0, "N/m", "Spring stiffness", min=0.0)
        d("damping", "parameter", 0.5, "N.s/m", "Viscous damping coefficient", min=0.0)
        d("x0", "parameter", 0.1, "m", "Initial position")
        d("v0", "parameter", 0.0, "m/s", "Initial velocity")
        d("F", "input", 0.0, "N", "External force on the mass")
        d("x", "output", 0.0, "m", "Position", depends_on=(), initial_depends_on=("x0",))
        d("v", "output", 0.0, "m/s", "Velocity", depends_on=(), initial_depends_on=("v0",))

    def initialize(self):
        self.state = np.array([self.values["x0"], self.values["v0"]])
        self._publish()

    def step(self, t, dt):
        m, k, c, f = (self.values[n] for n in ("mass", "stiffness", "damping", "F"))

        def rhs(y):
            return np.array([y[1], (f - k * y[0] - c * y[1]) / m])

        n = max(1, int(np.ceil(dt / self.max_substep - 1e-9)))
        h = dt / n
        y = self.state  # rebound, not mutated: the base class snapshot stays valid anyway
        for _ in range(n):
            k1 = rhs(y)
            k2 = rhs(y + 0.5 * h * k1)
            k3 = rhs(y + 0.5 * h * k2)
            k4 = rhs(y + h * k3)
            y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        if not np.all(np.isfinite(y)):
            raise FmuError(f"state became non-finite at t={t + dt:g}")
        self.state = y
        self._publish()

    def _publish(self):
        self.values["x"], self.values["v"] = (float(q) for q in self.state)
