"""Named test tolerances, each with the reason for its size."""

# Elastica (mjvault.elastica) and its table (mjvault.poletable).
# The m = 0 closed form is exact: DESIGN §7 asks the solver for 1e-8.
ELASTICA_CLOSED_FORM_RTOL = 1e-8
# Newton stops at nondimensional residuals of 1e-12; outputs move by ~1e-11.
ELASTICA_RESIDUAL_ATOL = 1e-9
# Two ok solves of one (c, m) from different starts: both residuals ≤ 1e-12.
ELASTICA_WARM_COLD_RTOL = 1e-9
# ODE shooting (DOP853, rtol 1e-11) agrees to ~1e-12; fsolve stops at 1e-13.
ELASTICA_SHOOTING_RTOL = 1e-8
# Central differences with a step of 1e-5 L: truncation ~1e-10, rounding ~1e-10.
ELASTICA_ENERGY_FD_RTOL = 1e-7
# The table promises these inside valid cells (mjvault.poletable.RTOL, ATOL_RAD).
POLETABLE_RTOL = 1e-7
POLETABLE_ATOL_RAD = 1e-8
# force() and evaluate() run the same patch arithmetic; hypot and atan2 come
# from math and numpy and may differ in the last bit.
POLETABLE_FAST_PATH_RTOL = 1e-15

# Coupled simulation (mjvault.simulate).
# DESIGN §5.5 / issue #2: the energy ledger must close to 0.1 % of the initial energy;
# RK4 at 5 ms drifts ~0.1 J (DESIGN §8) and the trapezoid works are O(dt²).
LEDGER_RTOL = 1e-3
# dL_y/dt = M g x_com integrated by the trapezoid rule on the 5 ms samples: O(dt²)
# quadrature error ~1e-5 of the momentum scale, RK4 error smaller still.
ANGULAR_MOMENTUM_RTOL = 1e-4
# The release sub-step is solved to |chord − target| ≤ 1e-13 target or a bracket of
# 1e-12 dt (chord rate ≤ 30 m/s → ≤ 1e-13 m); round-off in hypot.
RELEASE_CHORD_RTOL = 1e-10
# Issue #2: the height must change by < 1 mm when the step is quartered.
STEP_CONVERGENCE_M = 1e-3
