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

# TMT reference dynamics (mjvault.reference.tmt).
# Central differences with a step of 1e-6: truncation ~1e-12, rounding ~1e-10.
TMT_DERIVATIVE_ATOL = 1e-8
# Tᵀ M T against mj_fullM and eq. B.16 against mj_forward: the same rigid-body
# mechanics in different arithmetic, condition number of the mass matrix ~1e3.
TMT_MUJOCO_ACCEL_RTOL = 1e-9
# Free flight: Newton's second law for the whole body from eq. B.16, round-off only.
TMT_FREE_FLIGHT_ATOL = 1e-9
# Zero-torque RK4 vault at 5 ms: measured drift 0.17 J of 4106 J (4e-5); the bound
# leaves a factor 2.5.
TMT_ENERGY_DRIFT_RTOL = 1e-4
# Same quadrature (trapezoid on 5 ms samples) as ANGULAR_MOMENTUM_RTOL.
TMT_ANGULAR_MOMENTUM_RTOL = 1e-4
# The simulator's pole table promises 1e-7 of the force (≈1.5e-4 N); over 0.9 s on
# the 7.2 kg arms that moves the hands by ≤ ~1e-5 m (measured 1.3e-10 m, the table
# being 4e-11 off along the vault); 100× inside the 1 mm of issue #3.
TMT_HAND_ATOL_M = 1e-5
# fsolve stops at a relative step of 1.49e-8 in (k, φ_tip); P ∝ A² amplifies it ~10×.
TMT_FSOLVE_RTOL = 1e-6

# Beam-chain pole (mjvault.reference.beamchain).
# Newton stops at hinge-moment residuals of 1e-11 B/L; MuJoCo's own force sum
# (springs + applied tip load) then balances to round-off of ~1e-12 B/L.
CHAIN_STATIC_RESIDUAL_RTOL = 1e-9
# At c/L = 1 − 1e-5 the large-deflection correction P/P_cr − 1 ≈ α²/8 ≈ 5e-6.
CHAIN_EULER_LOAD_RTOL = 1e-4
# Take-off velocities from central differences of static solves 1e-5 s apart:
# truncation ~1e-9 m/s, Newton's 1e-13 L position tolerance / 1e-5 s ≈ 5e-8 m/s.
CHAIN_TAKEOFF_ATOL = 1e-6
# Chain-model ledger over 0.3 s: measured residual 0.23 J of 3830 J (6e-5), the hinge
# damping (τ_d = 1e-5 s) dissipating 0.05 J of it; a factor 3 of margin.
CHAIN_LEDGER_RTOL = 2e-4
# RK4 at half of its stability limit is converged: the default step and half of it
# give heights 0.02 mm apart over the benchmark vault (16 links, 0.2 kg).
CHAIN_STEP_CONVERGENCE_M = 1e-4
