"""Fig. 4 analog plots: OO matplotlib, ``ax=`` accepted, nothing shown."""

from __future__ import annotations

import numpy as np

from nmpc_gap.calibration.plots import plot_gap_distribution


def test_plot_gap_distribution_draws_bound_and_cutoff():
    from matplotlib.figure import Figure

    fig = Figure()
    ax = fig.add_subplot()
    gaps = np.random.default_rng(0).exponential(0.005, 1000)
    out = plot_gap_distribution(gaps, 0.03, epsilon=0.01, n_samples=300, ax=ax)
    assert out is ax
    xs = sorted(line.get_xdata()[0] for line in ax.get_lines())
    assert xs == sorted([0.03, float(np.quantile(gaps, 0.99, method="higher"))])
    assert "N_p = 300" in ax.get_title()


def test_plot_without_axes_makes_a_standalone_figure():
    import subprocess
    import sys

    ax = plot_gap_distribution([0.0, 0.01, np.nan], 0.02)
    assert ax.figure is not None
    # pyplot must not be imported by the plot; checked in a fresh interpreter, since any other
    # test in this process may have imported it
    code = ("import sys; from nmpc_gap.calibration.plots import plot_gap_distribution; "
            "plot_gap_distribution([0.0, 0.01], 0.02); "
            "assert 'matplotlib.pyplot' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
