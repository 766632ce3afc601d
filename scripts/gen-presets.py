#!/usr/bin/env python3
"""Writes config/<model>.toml for the seven UR presets.

Geometry, masses and centres of mass are UR's published DH/dynamics table. UR publishes no inertia
tensors, so they are approximated here, and the approximation is written into each file:
  - links 2 and 3 (upper arm, forearm): solid cylinders along the link frame's x axis, length |a_i|,
  - links 1, 4, 5, 6 (compact joint housings): solid cylinders along the link frame's z axis with
    length = 2 x radius,
  radius 0.060 m for 150 N*m-class and larger joints, 0.045 m for the smaller ones. Each tensor is
  about the link's centre of mass with the axes of its DH frame.

Drive parameters follow the UR5 joint table (docs/architecture.md, "Physical parameters"); other
presets scale them by torque class (UR's published joint torque limits): the stiffness, rotor
inertia and motor constants of a torque class are the same in every preset, so that the stiffness sweep varies K alone.

Every preset gets the same [safety] table (SAFETY below: the defaults of src/config/safety.rs,
written out so that a file says what it is held to). A preset's [control] tables come from
`urcan tune --write` and are kept: everything from the "# Controller gains" line of an existing
file on is carried over unchanged.

Run from the repository root: python3 scripts/gen-presets.py
"""
import math

PI = math.pi
ALPHA = [PI / 2, 0.0, 0.0, PI / 2, -PI / 2, 0.0]

# name: (label, d1, a2, a3, d4, d5, d6, masses, coms, torque classes, velocity limits deg/s)
MODELS = {
    "ur3": ("UR3", 0.1519, -0.24365, -0.21325, 0.11235, 0.08535, 0.0819,
            [2.0, 3.42, 1.26, 0.8, 0.8, 0.35],
            [[0, -0.02, 0], [0.13, 0, 0.1157], [0.05, 0, 0.0238], [0, 0, 0.01], [0, 0, 0.01], [0, 0, -0.02]],
            [56, 56, 28, 12, 12, 12], [180, 180, 180, 360, 360, 360]),
    "ur5": ("UR5", 0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823,
            [3.7, 8.393, 2.33, 1.219, 1.219, 0.1879],
            [[0, -0.02561, 0.00193], [0.2125, 0, 0.11336], [0.15, 0, 0.0265], [0, -0.0018, 0.01634],
             [0, 0.0018, 0.01634], [0, 0, -0.001159]],
            [150, 150, 150, 28, 28, 28], [180] * 6),
    "ur10": ("UR10", 0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922,
             [7.1, 12.7, 4.27, 2.0, 2.0, 0.365],
             [[0.021, 0, 0.027], [0.38, 0, 0.158], [0.24, 0, 0.068], [0, 0.007, 0.018], [0, 0.007, 0.018],
              [0, 0, -0.026]],
             [330, 330, 150, 56, 56, 56], [120, 120, 180, 180, 180, 180]),
    "ur3e": ("UR3e", 0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921,
             [1.98, 3.4445, 1.437, 0.871, 0.805, 0.261],
             [[0, -0.02, 0], [0.13, 0, 0.1157], [0.05, 0, 0.0238], [0, 0, 0.01], [0, 0, 0.01], [0, 0, -0.02]],
             [56, 56, 28, 12, 12, 12], [180, 180, 180, 360, 360, 360]),
    "ur5e": ("UR5e", 0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996,
             [3.761, 8.058, 2.846, 1.37, 1.3, 0.365],
             [[0, -0.02561, 0.00193], [0.2125, 0, 0.11336], [0.15, 0, 0.0265], [0, -0.0018, 0.01634],
              [0, 0.0018, 0.01634], [0, 0, -0.001159]],
             [150, 150, 150, 28, 28, 28], [180] * 6),
    "ur10e": ("UR10e", 0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655,
              [7.369, 13.051, 3.989, 2.1, 1.98, 0.615],
              [[0.021, 0, 0.027], [0.38, 0, 0.158], [0.24, 0, 0.068], [0, 0.007, 0.018], [0, 0.007, 0.018],
               [0, 0, -0.026]],
              [330, 330, 150, 56, 56, 56], [120, 120, 180, 180, 180, 180]),
    "ur16e": ("UR16e", 0.1807, -0.4784, -0.36, 0.17415, 0.11985, 0.11655,
              [7.369, 10.45, 4.321, 2.18, 2.033, 0.907],
              [[0, -0.016, 0.030], [0.302, 0, 0.160], [0.194, 0, 0.065], [0, -0.009, 0.011], [0, 0.018, 0.012],
               [0, 0, -0.044]],
              [330, 330, 150, 56, 56, 56], [120, 120, 180, 180, 180, 180]),
}

N = 101.0
# torque class (link side N*m) -> (stiffness, spring damping, rotor inertia, flux linkage, rated current, max current)
CLASSES = {
    330: (1.0e5, 8.0, 1.5e-4, 0.009, 12.0, 30.0),
    150: (5.0e4, 5.0, 1.3e-4, 0.006, 8.0, 18.0),
    56: (2.5e4, 2.0, 5.0e-5, 0.005, 4.0, 9.0),
    28: (1.5e4, 1.0, 3.0e-5, 0.004, 3.0, 6.0),
    12: (1.0e4, 1.0, 2.0e-5, 0.003, 2.0, 4.0),
}
POLE_PAIRS = 10

# [safety]: (key, value, comment) as written into every preset; the values are the defaults of
# src/config/safety.rs (README, "Supervision", explains each).
SAFETY = [
    ("following_error_window_rad", "0.5", "|q_ref - q| beyond this ..."),
    ("following_error_time_ms", "20", "... for this long faults (0x6065/0x6066 in CSP drives too)"),
    ("drive_position_margin_rad", "0.05", "0x607D = position_limits widened by this"),
    ("speed_tolerance_rad_s", "0.2", "speed limit = velocity_limit + this (UR: 191 deg/s); 0x607F/0x6080"),
    ("speed_filter_hz", "20.0", "low-pass of the supervised joint speed"),
    ("speed_time_ms", "10", "filtered speed over the limit this long faults"),
    ("torque_sensor_bound_fraction", "0.1", "sensor vs motor side (N*tau_m - B*thetadd - friction), of torque_limit ..."),
    ("torque_sensor_time_ms", "20", "... for this long faults"),
    ("torque_sensor_observer_hz", "8.0", "bandwidth of that momentum observer"),
    ("standstill_window_rad", "0.05", "held arm (stop, disabled) drifting beyond this ..."),
    ("standstill_time_ms", "20", "... for this long faults"),
    ("stop_torque_limit_fraction", "0.8", "the bridge's torque limit while stopping, of torque_limit"),
]
# The joint-torque sensor 0x2000 is INTEGER16 in 0.01 N*m: it reads at most 327.67 N*m, and the
# configuration refuses a torque_limit it cannot represent. The 330 N*m class (UR's published
# figure) is limited to the sensor's range, rounded down to a whole N*m.
SENSOR_MAX = 327.67


def torque_limit(tc):
    return float(min(tc, math.floor(SENSOR_MAX)))



def cyl(m, r, length, axis):
    across = m * (3 * r * r + length * length) / 12.0
    along = m * r * r / 2.0
    ix, iy, iz = (along, across, across) if axis == "x" else (across, across, along)
    return [ix, iy, iz, 0.0, 0.0, 0.0]


def fmt(v):
    return repr(float(v))


def arr(vs):
    return "[" + ", ".join(fmt(v) for v in vs) + "]"


def write(key):
    label, d1, a2, a3, d4, d5, d6, masses, coms, classes, vlim = MODELS[key]
    d = [d1, 0, 0, d4, d5, d6]
    a = [0, a2, a3, 0, 0, 0]
    out = []
    out.append(f"# {label}: geometry, masses and centres of mass from UR's published DH table.")
    out.append("# Generated by scripts/gen-presets.py, which documents every approximation:")
    out.append("# inertia tensors are solid-cylinder approximations (UR publishes none);")
    out.append("# drive parameters: the UR5 table of docs/architecture.md, scaled by torque class.")
    out.append(f'name = "{label}"')
    out.append("# gravity in the base frame, m/s^2 (base mounted upright)")
    out.append("gravity = [0.0, 0.0, -9.81]")
    out.append("")
    out.append("[kinematics]")
    out.append("# standard DH, frame i on link i; UR's own table (negative a2, a3)")
    out.append(f"d = {arr(d)}")
    out.append(f"a = {arr(a)}")
    out.append(f"alpha = {arr(ALPHA)}")
    out.append("")
    out.append("# Tool payload at the flange: none by default.")
    out.append("[payload]")
    out.append("mass = 0.0")
    out.append("com = [0.0, 0.0, 0.0]")
    for i in range(6):
        big = classes[i] >= 150
        r = 0.060 if big else 0.045
        if i in (1, 2):
            inertia = cyl(masses[i], r, abs(a[i]), "x")
            how = f"solid cylinder r={r} m along x, length |a{i+1}|={abs(a[i])} m"
        else:
            inertia = cyl(masses[i], r, 2 * r, "z")
            how = f"solid cylinder r={r} m along z, length {2*r:.3f} m"
        out.append("")
        out.append("[[links]]")
        out.append(f"# link {i+1}: inertia = {how}")
        out.append(f"mass = {fmt(masses[i])}")
        out.append(f"com = {arr(coms[i])}")
        out.append("# [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] about the centre of mass, kg*m^2")
        out.append(f"inertia = {arr(round(x, 9) for x in inertia)}")
    for i in range(6):
        tc = classes[i]
        k, damp, jm, psi, irated, imax = CLASSES[tc]
        kt = 1.5 * POLE_PAIRS * psi
        tl = torque_limit(tc)
        out.append("")
        out.append("[[joints]]")
        out.append(f"# joint {i+1}: {tc} N*m class; kt = 1.5*np*psi_f = {kt:.4f} N*m/A; "
                   f"B = N^2*Jm = {N*N*jm:.3f} kg*m^2; limit needs {tl/N/kt:.2f} A of {imax} A")
        out.append(f"node_id = {i+1}")
        out.append(f"gear_ratio = {fmt(N)}")
        out.append(f"stiffness = {fmt(k)}")
        out.append(f"spring_damping = {fmt(damp)}")
        out.append(f"rotor_inertia = {jm!r}")
        out.append(f"pole_pairs = {POLE_PAIRS}")
        out.append(f"flux_linkage = {psi!r}")
        out.append(f"rated_current = {fmt(irated)}")
        out.append(f"rated_torque = {fmt(round(kt * irated, 9))}")
        out.append(f"max_current = {fmt(imax)}")
        out.append(f"torque_limit = {fmt(tl)}")
        out.append("viscous_friction = 0.5")
        out.append("coulomb_friction = 1.0")
        out.append(f"position_limits = [{fmt(-2*PI)}, {fmt(2*PI)}]")
        out.append(f"velocity_limit = {fmt(round(math.radians(vlim[i]), 6))}")
        out.append(f"acceleration_limit = {fmt(10.0 if big else 20.0)}")
        out.append("# 17-bit absolute motor encoder")
        out.append("encoder_counts = 131072")
    out.append("")
    out.append("# Supervision (bridge::supervisor) and the drives' own limits; every check always on.")
    out.append("[safety]")
    for k, v, comment in SAFETY:
        out.append(f"# {comment}")
        out.append(f"{k} = {v}")
    path = f"config/{key}.toml"
    tail = []
    try:
        with open(path) as f:
            lines = f.read().splitlines()
        for i, line in enumerate(lines):
            if line.startswith("# Controller gains"):
                tail = [""] + lines[i:]
                break
    except FileNotFoundError:
        pass
    with open(path, "w") as f:
        f.write("\n".join(out + tail) + "\n")


for key in MODELS:
    write(key)
