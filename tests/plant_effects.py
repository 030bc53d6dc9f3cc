"""Every optional plant effect on at once, for the cross-checks against the scipy ODE (tests/verify/)."""

# a 40 Hz second-order spool, 1 ms delay, deadband, 5x typical leakage, 1 % air, a relief valve at 6 MPa (the
# crosscheck run reaches 6.01 MPa)
EFFECTS = dict(valve_bandwidth_hz=40.0, valve_delay=1e-3, valve_deadband=0.1, leakage_internal=1.25e-12,
               leakage_external=5e-14, air_fraction=0.01, relief_pressure=6.0e6, relief_gain=1e-9)
