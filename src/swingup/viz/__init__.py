"""Figures of a design (the paper's Figs. 7-10, the gain schedule) and the swing-up animation.

Every function returns a :class:`matplotlib.figure.Figure` (or writes a file) without touching
:mod:`matplotlib.pyplot`: nothing is shown, no global state is changed, and the functions can run
in threads and on machines without a display.

Examples
--------
>>> import tempfile
>>> from swingup.pipeline import design
>>> from swingup.viz import save_figures
>>> d = design("paper")
>>> with tempfile.TemporaryDirectory() as tmp:
...     paths = save_figures(d, d.simulate(), d.simulate(closed_loop=False), tmp)
>>> sorted(paths)
['fig10_tracking', 'fig7_8_reference', 'fig9_open_vs_closed', 'gains', 'swingup']
"""

from .animation import frame_times, save_animation
from .figures import (
    DPI,
    FIGURE_FILES,
    FIGURE_FORMATS,
    check_dpi,
    figure_formats,
    gains_figure,
    infer_horizon,
    open_closed_figure,
    reference_figure,
    save_figures,
    tracking_figure,
)

__all__ = [
    "reference_figure",
    "open_closed_figure",
    "tracking_figure",
    "gains_figure",
    "save_animation",
    "save_figures",
    "frame_times",
    "infer_horizon",
    "FIGURE_FILES",
    "FIGURE_FORMATS",
    "figure_formats",
    "check_dpi",
    "DPI",
]
