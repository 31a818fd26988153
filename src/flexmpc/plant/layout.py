"""Index layout of the twin's state and constant vectors, shared by the numba kernel and the
plain-numpy reference (:mod:`flexmpc.plant.dynamics` and :mod:`flexmpc.plant.reference`).

State vector ``s`` (float64), mechanics in mm, N, kg, s; web transport in SI units:

======================  ===========================================================
index                   quantity
======================  ===========================================================
``Y1, Y2``              vertical displacement of the inner / outer end (mm), + presses
``V1, V2``              their velocities (mm/s)
``I1, I2``              coil currents (A)
``Q0 .. Q0+n-1``        viscoelastic over-stress of each contact strip (N)
``w + OMEGA_U``         unwind roller speed (rad/s), ``w = Q0 + n``
``w + OMEGA_R``         rewind roller speed (rad/s)
``w + TENSION``         web span tension (N)
``w + INT_V``           speed-loop integrator (N m)
``w + INT_T``           tension-loop integrator (N m)
``w + THETA_P``         print-roller angle (rad)
``w + THETA_I``         impression-roller angle (rad)
``w + THETA_R``         rewind-roller angle (rad)
``w + TIME``            time since reset (s)
======================  ===========================================================
"""

from __future__ import annotations

Y1, Y2, V1, V2, I1, I2 = 0, 1, 2, 3, 4, 5
Q0 = 6
OMEGA_U, OMEGA_R, TENSION, INT_V, INT_T, THETA_P, THETA_I, THETA_R, TIME = range(9)
N_WEB = 9

# constant vector ``c``
(
    C_KF,  # flexure stiffness, N/mm
    C_YS,  # flexure stiffening length, mm
    C_CF,  # flexure damping, N s/mm
    C_RANGE,  # flexure range, mm
    C_KSTOP,  # hard-stop stiffness, N/mm
    C_MI11,  # inverse mass matrix, 1/kg
    C_MI12,
    C_MI22,
    C_KT1,  # force constant x coil factor, N/A
    C_KT2,
    C_KAPPA,  # stroke loss, 1/mm^2
    C_ALPHA_T,  # magnet temperature coefficient, 1/K
    C_G,  # amplifier gain, A/V
    C_TAU_A,  # amplifier time constant, s
    C_GAP1,  # misalignment gap, mm
    C_GAP2,
    C_LA,  # flexure (and load-cell) span, mm
    C_KS0,  # strip stiffness at the initial modulus, N/mm^n
    C_N,  # contact exponent
    C_CZ,  # strip damping at the reference indentation, N s/mm
    C_DREF,  # reference indentation, mm
    C_TAUV,  # viscoelastic time constant, s
    C_BETA,  # viscoelastic ratio
    C_ALPHA_E,  # stamp modulus temperature coefficient, 1/K
    C_E1,  # print-roller runout 1x, mm
    C_E2,  # print-roller runout 2x, mm
    C_ET,  # print-roller tilt runout at the strip edge, mm
    C_EI,  # impression-roller runout, mm
    C_PH1,  # phases, rad
    C_PH2,
    C_PHT,
    C_PHI,
    C_RP,  # print-roller radius, mm
    C_RI,  # impression-roller radius, mm
    C_XC,  # centre of the contact width, mm from the inner end
    C_HALFW,  # half contact width, mm
    C_THETA0,  # initial temperature offset, K
    C_DRIFT,  # temperature drift, K/s
    C_AE,  # web axial stiffness A*E, N
    C_LSPAN,  # span length, m
    C_RW,  # winder radius, m
    C_JW,  # winder inertia, kg m^2
    C_BW,  # winder friction, N m s
    C_ER,  # rewind eccentricity, m
    C_PHR,  # its phase, rad
    C_VREF,  # web speed set point, m/s
    C_TREF,  # tension set point, N
    C_KPV,
    C_KIV,
    C_KPT,
    C_KIT,
    C_KDT,
) = range(52)
N_CONST = 52

# per-period disturbance inputs ``d``
D_TENSION_NOISE, D_REWIND_TORQUE = 0, 1
N_DIST = 2

# kernel outputs ``o``
O_R1, O_R2, O_TENSION, O_MAX_ABS_Y = 0, 1, 2, 3
N_OUT = 4


def state_size(n_strips: int) -> int:
    """Length of the state vector for ``n_strips`` contact strips."""
    return Q0 + n_strips + N_WEB
