# Cython's view of controllers.py (tmr_cosim.core_build): what the blocks' C kernels
# (tmr_core.kernels) call, without the GIL.  The definitions are controllers.py's.
from tmr_core.mathfn cimport State6, State7

cdef class KinematicParams:
    cdef readonly double k1, k2, k3

cdef class FXZNNParams:
    cdef readonly double m, I, b, r, gamma, g1, g2, g3, l1, l2

cdef State7 kinematic_c(double x, double y, double theta, double x_d, double y_d,
                        double theta_d, double v_d, double omega_d, double dv_d,
                        double domega_d, double v_hat, double omega_hat,
                        KinematicParams p) noexcept nogil
cdef double phi_c(double e, FXZNNParams p) noexcept nogil
cdef State6 fxznn_c(double v_c, double omega_c, double dv_c, double domega_c, double v_hat,
                    double omega_hat, double rho3_hat, double rho4_hat, double iota_v,
                    double iota_omega, double n_v, double n_omega,
                    FXZNNParams p) noexcept nogil
