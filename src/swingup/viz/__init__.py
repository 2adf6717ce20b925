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

from .animation import save_animation
from .figures import FIGURE_FILES, FIGURE_FORMATS, gains_figure, open_closed_figure, reference_figure, save_figures, tracking_figure
from .identify import plot_identification
from .realtime import save_realtime_figures
from .report import write_report
from .roa import plot_funnel, roa_table, write_roa
from .robust import plot_apparatus_run, write_robust
from .tuning import table_rows, write_tuning_outputs

__all__ = [
    # a design's figures
    "save_figures",
    "reference_figure",
    "open_closed_figure",
    "tracking_figure",
    "gains_figure",
    "FIGURE_FILES",
    "FIGURE_FORMATS",
    "save_animation",
    # the other commands' outputs
    "plot_apparatus_run",
    "write_robust",
    "write_roa",
    "plot_funnel",
    "plot_identification",
    "roa_table",
    "write_tuning_outputs",
    "table_rows",
    "save_realtime_figures",
    # the HTML report
    "write_report",
]
