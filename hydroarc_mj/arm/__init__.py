"""The machine: its parameters, the hydraulics, the MJCF model, the native callbacks, the analytic
rigid-body model and the plant (:class:`~hydroarc_mj.arm.plant.HydraulicArm`). The bottom layer: it
imports nothing else of hydroarc_mj."""
