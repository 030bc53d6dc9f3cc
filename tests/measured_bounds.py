"""Tracking-error bounds of every controller and case: MARGIN x values measured with the paper gains
(MEASURED), with the tuned gains (MEASURED_TUNED) and on the held-out scenarios with the tuned gains
(HELDOUT_TUNED); plant step 0.125 ms, controller 1 kHz, seed 0 (`hydroarc study` and `hydroarc compare`
print the same numbers). A retuning (controllers/tuned_gains.toml) re-measures the tuned tables.
One table for all test modules, so that a re-measurement changes it in one place."""

from hydroarc_mj.run.result import ERROR_KEY

MARGIN = 1.4
LATE, RMS = ERROR_KEY, "rms_e"
# (case, controller): (max |e| after 0.5 s, RMS e) [rad] (swing, boom, stick)
MEASURED = {
    ("no_load", "backstepping"): ((2.65e-5, 4.68e-5, 7.02e-5), (1.31e-5, 2.61e-5, 4.49e-5)),
    ("load", "backstepping"): ((6.06e-4, 9.71e-4, 9.43e-4), (1.19e-4, 5.45e-4, 5.31e-4)),
    ("noise", "backstepping"): ((9.77e-5, 1.07e-4, 1.54e-4), (2.51e-5, 3.19e-5, 5.10e-5)),
    ("no_load", "independent"): ((1.31e-4, 6.02e-4, 6.58e-4), (2.76e-5, 1.63e-4, 1.36e-4)),
    ("load", "independent"): ((1.34e-3, 1.74e-3, 2.48e-3), (3.77e-4, 5.92e-4, 8.59e-4)),
    ("noise", "independent"): ((2.86e-4, 6.64e-4, 7.30e-4), (8.05e-5, 1.78e-4, 1.43e-4)),
    ("no_load", "observer"): ((4.46e-5, 1.37e-4, 1.10e-4), (9.00e-6, 2.12e-5, 3.17e-5)),
    ("load", "observer"): ((7.80e-5, 8.10e-4, 3.88e-4), (1.86e-5, 4.70e-4, 2.11e-4)),
    ("noise", "observer"): ((7.15e-5, 1.27e-4, 1.35e-4), (2.30e-5, 2.62e-5, 3.63e-5)),
    ("no_load", "overparam"): ((6.30e-5, 1.04e-4, 1.21e-4), (1.19e-5, 1.75e-5, 3.14e-5)),
    ("load", "overparam"): ((4.27e-4, 4.64e-4, 1.13e-3), (1.09e-4, 1.41e-4, 3.19e-4)),
    ("noise", "overparam"): ((1.35e-4, 1.65e-4, 1.73e-4), (3.80e-5, 4.03e-5, 4.60e-5)),
    ("no_load", "pid"): ((5.81e-3, 3.13e-3, 1.80e-3), (1.42e-3, 5.43e-4, 3.91e-4)),
    ("load", "pid"): ((3.32e-2, 1.76e-2, 1.06e-2), (1.01e-2, 4.44e-3, 2.84e-3)),
    ("noise", "pid"): ((5.79e-3, 3.14e-3, 1.81e-3), (1.41e-3, 5.43e-4, 3.91e-4)),
}


def late_bound(case: str, controller: str):
    """MARGIN x the measured max |e| after 0.5 s."""
    return tuple(MARGIN * v for v in MEASURED[case, controller][0])

# The same with the tuned gains (controllers/tuned_gains.toml): `hydroarc study` (its tuned runs)
MEASURED_TUNED = {
    ("no_load", "backstepping"): ((0.000151, 0.000501, 5.68e-05), (7.92e-05, 0.000281, 3.52e-05)),
    ("no_load", "independent"): ((0.0004, 0.00031, 3.68e-05), (9.77e-05, 0.000143, 6.05e-06)),
    ("no_load", "observer"): ((5.97e-05, 1.9e-05, 1.33e-05), (8.33e-06, 2.08e-06, 1.65e-06)),
    ("no_load", "overparam"): ((0.000146, 2.25e-05, 0.000156), (7.94e-05, 3.75e-06, 4.98e-05)),
    ("no_load", "pid"): ((0.00213, 0.00531, 0.000458), (0.000781, 0.00125, 0.000189)),
    ("load", "backstepping"): ((0.00431, 0.00925, 0.000761), (0.000832, 0.00577, 0.000416)),
    ("load", "independent"): ((0.00146, 0.00212, 0.000212), (0.000305, 0.00109, 5.39e-05)),
    ("load", "observer"): ((0.000202, 8.18e-05, 5.37e-05), (3.02e-05, 0.00014, 9.51e-06)),
    ("load", "overparam"): ((0.000618, 0.00187, 0.00153), (0.000261, 0.000336, 0.000339)),
    ("load", "pid"): ((0.0369, 0.0448, 0.00195), (0.0134, 0.018, 0.000601)),
    ("noise", "backstepping"): ((0.000212, 0.000545, 0.000161), (8.51e-05, 0.000284, 4.38e-05)),
    ("noise", "independent"): ((0.00042, 0.000351, 8.73e-05), (0.000105, 0.000146, 2.09e-05)),
    ("noise", "observer"): ((0.000134, 8.87e-05, 8.56e-05), (3.12e-05, 2.32e-05, 2.17e-05)),
    ("noise", "overparam"): ((0.000227, 8.72e-05, 0.000202), (0.0001, 2.44e-05, 5.52e-05)),
    ("noise", "pid"): ((0.00212, 0.00532, 0.000432), (0.000789, 0.00125, 0.000177)),
}

# held-out scenarios (scenarios/heldout/), tuned gains: max |e| after 0.5 s [rad] (`hydroarc compare`)
HELDOUT_TUNED = {
    ("disturbance-beyond-bounds", "backstepping"): (0.00142, 0.00642, 0.000721),
    ("disturbance-beyond-bounds", "independent"): (0.00187, 0.00186, 3.49e-05),
    ("disturbance-beyond-bounds", "observer"): (0.00369, 0.00394, 0.0103),
    ("disturbance-beyond-bounds", "overparam"): (0.00145, 0.00298, 0.00189),
    ("disturbance-beyond-bounds", "pid"): (0.0198, 0.0246, 0.000713),
    ("disturbance", "backstepping"): (0.000994, 0.0027, 0.000319),
    ("disturbance", "independent"): (0.00136, 0.00081, 3.69e-05),
    ("disturbance", "observer"): (0.000145, 0.000427, 3.3e-05),
    ("disturbance", "overparam"): (0.000913, 0.000228, 0.000208),
    ("disturbance", "pid"): (0.0137, 0.0106, 0.000691),
    ("fast-motion-30kg-noise", "backstepping"): (0.00478, 0.00875, 0.000663),
    ("fast-motion-30kg-noise", "independent"): (0.00149, 0.00215, 0.00023),
    ("fast-motion-30kg-noise", "observer"): (0.000172, 0.000134, 0.000107),
    ("fast-motion-30kg-noise", "overparam"): (0.000735, 0.0013, 0.00148),
    ("fast-motion-30kg-noise", "pid"): (0.0264, 0.0331, 0.00135),
    ("noise-x3", "backstepping"): (0.000288, 0.000712, 0.00037),
    ("noise-x3", "independent"): (0.000579, 0.000477, 0.000247),
    ("noise-x3", "observer"): (0.000283, 0.00025, 0.000242),
    ("noise-x3", "overparam"): (0.000569, 0.000231, 0.000476),
    ("noise-x3", "pid"): (0.00188, 0.00571, 0.000668),
    ("other-motion-15kg", "backstepping"): (0.00127, 0.00353, 0.000339),
    ("other-motion-15kg", "independent"): (0.000719, 0.000931, 0.000175),
    ("other-motion-15kg", "observer"): (0.000151, 0.000159, 5.45e-05),
    ("other-motion-15kg", "overparam"): (0.000325, 9.4e-05, 0.000839),
    ("other-motion-15kg", "pid"): (0.014, 0.0184, 0.00139),
    ("payload-45kg", "backstepping"): (0.00665, 0.0138, 0.00114),
    ("payload-45kg", "independent"): (0.00177, 0.00269, 0.000285),
    ("payload-45kg", "observer"): (0.000251, 8.84e-05, 8.58e-05),
    ("payload-45kg", "overparam"): (0.000899, 0.00187, 0.00161),
    ("payload-45kg", "pid"): (0.0608, 0.0636, 0.00246),
}
