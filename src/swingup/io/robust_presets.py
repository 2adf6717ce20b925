"""The designs ``swingup robust --preset NAME`` tests by default: each preset made for the apparatus.

``swingup run --preset NAME`` designs the built-in case (:data:`swingup.pipeline.CASES`) for the
design model. On the paper's rig (speed loop, 2048-count encoders, backward differences) under the
standard uncertainty some of them need more than that; :data:`ROBUST_PRESETS` holds, per preset, the
experiment file that ``swingup robust --preset NAME`` uses instead (``--plain-preset`` tests the
built-in case as ``swingup run`` designs it). An entry may choose the velocity estimator in its
``[sensors]`` (the encoders stay the rig's). A preset without an entry is tested as it is. The
measurements behind each entry are in ``benchmarks/robust_ablation.py`` and the README.
"""

from __future__ import annotations

from typing import Any

ROBUST_PRESETS: dict[str, str] = {
    "triple": """\
# The triple preset made for the apparatus (swingup robust --preset triple).
preset = "triple"
name = "triple"

[problem]
T = 4.0                             # s (the preset's 3 s lands in aggressive local optima)
track = 0.30                        # m, planning bound |x| <= 0.30: a 22 cm reserve for the tracking error
track_end = 0.52                    # m, the physical track stays the rig's
n_intervals = 600                   # a 6.7 ms mesh
transcription = "hermite_simpson"
defect_tol = 0.05
# the bounds at the knots and midpoints, as the weights were tuned (the 22 cm reserve covers what
# the path does between them); the convex-hull bounds land the multi-start in other, less robust optima
transcription_options = { path_bounds = "points" }

[lqr]                               # searched on Monte Carlo success, then the cart's weights
#     phi1  dphi1 phi2  dphi2 phi3  dphi3 x       dx   raised for the filter (x 10, dx x 5.7)
Q = [13.8, 1.93, 23.5, 1.09, 29.0, 8.33, 1100.0, 23.0]
R = 9.14

[sensors]                           # the paper's encoders, the rates from a Kalman filter that
angle_counts = 2048                 # trusts its model for the links (0.5 rad/s^2) and the cart
cart_resolution = 1e-5              # encoder for the cart's acceleration (100 m/s^2: the speed
velocity = "kalman"                 # loop's tau is not known)
kalman_accel_angle = 0.5
kalman_accel_cart = 100.0

[simulation]
t_end = 6.0

[trajectory]                        # every start; the optimum kept by its Monte Carlo success on the rig
criterion = "robust"
guesses = ["linear", "smooth", "swing"]
swing_seeds = 2
max_iter = 800
""",
}
"""Per preset name, the experiment file (TOML text) of ``swingup robust --preset NAME``."""


def robust_preset_config(name: str) -> Any:
    """The :class:`~swingup.io.ExperimentConfig` ``swingup robust --preset name`` tests (``None``:
    the preset as it is, it has no entry in :data:`ROBUST_PRESETS`)."""
    from .config import load_config

    text = ROBUST_PRESETS.get(name)
    return None if text is None else load_config(text)
