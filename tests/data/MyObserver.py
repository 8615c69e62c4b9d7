from pythonfmu import Fmi2Causality, Fmi2Slave, Real
import math

class MyObserver(Fmi2Slave):
    """Velocities by finite differences of the measured pose, no disturbance estimate."""
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for n in ("x", "y", "theta", "tau_l", "tau_r"):
            setattr(self, n, 0.0); self.register_variable(Real(n, causality=Fmi2Causality.input))
        for n in ("v_hat", "omega_hat", "rho3_hat", "rho4_hat", "iota_v", "iota_omega",
                  "psi_hat", "theta_hat"):
            setattr(self, n, 0.0); self.register_variable(Real(n, causality=Fmi2Causality.output))
        self._prev = None
    def do_step(self, t, h):
        if self._prev is not None:
            px, py, pth = self._prev
            self.v_hat = math.hypot(self.x - px, self.y - py) / h
            self.omega_hat = (self.theta - pth) / h
        self._prev = (self.x, self.y, self.theta)
        self.theta_hat = self.theta
        return True
