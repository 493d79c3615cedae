"""jaxdig.plots on hand-made datasets: every figure renders to a file with the
expected axes, and what it draws is the data (colours by ejection order,
displacement lines, the fitted lines' slopes, the nearest and furthest
realisations)."""

import numpy as np
import pytest
from matplotlib.figure import Figure

from jaxdig import analysis, plots
from jaxdig.errors import JaxdigError
from test_analysis import make_results, sample_discrete_power_law, sample_power_law, track

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def run():
    """Three realisations, 5 ejection events in the first (grains 0..4 of 8,
    in that order), 40 in the others; the third travels furthest."""
    rng = np.random.default_rng(0)
    kinds, positions = [], []
    for r, count in enumerate((4, 39, 39)):
        dl = sample_power_law(rng, 0.8, count, 0.01, 0.2) * (1 + r)
        dn = sample_discrete_power_law(rng, 0.8, count, 1, 60)
        k, p = track(dl, dn, angles=rng.uniform(-0.4, 0.4, count), start=(5.0, 6.0))
        kinds.append(k)
        positions.append(p)
    forces = [np.column_stack([rng.exponential(1.0, len(k)), rng.exponential(0.5, len(k))])
              for k in kinds]
    return make_results(kinds, positions, forces=forces, n_grains=8)


@pytest.fixture(scope="module")
def analysed(run):
    return analysis.analyze(run, n_boot=0)


def _saved(fig, path):
    assert isinstance(fig, Figure)
    data = path.read_bytes()
    assert data.startswith(PNG) and len(data) > 5000
    return fig


def test_configuration_colours_relocated_grains_by_ejection_order(run, tmp_path):
    fig = _saved(plots.configuration(run, 0, path=tmp_path / "c.png"), tmp_path / "c.png")
    before, after = fig.axes[:2]
    assert before.get_xlabel() == "x [d_s]" and before.get_ylabel() == "y [d_s]"
    assert before.get_title().startswith("before") and after.get_title().startswith("after")
    grains = before.collections[0]
    assert len(grains.get_paths()) == 8
    face = grains.get_facecolors()
    assert face[0][0] > face[0][2] + 0.5           # the first ejected grain is red
    assert face[4][2] > face[4][0] + 0.3           # the last is blue
    assert np.allclose(face[5:, 0], face[5:, 2]) and np.allclose(face[5:, 0], face[5:, 1])
    # the grains are drawn to scale: a small grain's circle has radius 1/2
    radius = np.ptp(grains.get_paths()[0].vertices[:, 0]) / 2
    assert radius == pytest.approx(0.5, rel=1e-6)
    lines = after.collections[-1]
    segments = lines.get_segments()
    first, last = run.initial_positions.values[0], run.final_positions.values[0]
    np.testing.assert_allclose([s[0] for s in segments], first)
    np.testing.assert_allclose([s[1] for s in segments], last)
    colours = lines.get_colors()
    assert np.all(colours[:5, 0] > 0.8) and np.all(colours[5:, 0] < 0.5)
    assert fig.axes[-1].get_ylabel() == "ejection order"


def test_trajectory_marks_the_positions_after_each_ejection(run, analysed, tmp_path):
    fig = _saved(plots.trajectory(run, 1, path=tmp_path / "t.png"), tmp_path / "t.png")
    xy, xn = fig.axes
    assert (xy.get_xlabel(), xy.get_ylabel()) == ("x [d_s]", "y [d_s]")
    assert (xn.get_xlabel(), xn.get_ylabel()) == ("N_push / N_push^tot", "x [d_s]")
    green = [line for line in xy.lines if line.get_label() == "after each ejection"][0]
    events = analysed.event_position.values[1]
    events = events[np.isfinite(events[:, 0])]
    np.testing.assert_allclose(np.column_stack(green.get_data()), events)
    fraction = xn.lines[0].get_xdata()
    assert fraction[0] == 0.0 and fraction[-1] == pytest.approx(1.0)


def test_caging_picks_the_nearest_and_furthest_realisations(run, tmp_path):
    fig = _saved(plots.caging([run], path=tmp_path / "k.png"), tmp_path / "k.png")
    (ax,) = fig.axes
    assert ax.get_xlabel() == "N_push / N_push^tot" and ax.get_ylabel() == "(x - x_0) / D_d"
    labels = [line.get_label() for line in ax.lines if not line.get_label().startswith("_")]
    assert labels == ["tiny nearest (r=0)", "tiny furthest (r=2)"]
    furthest = ax.lines[2]
    x = furthest.get_ydata()
    final = run.digger_position.values[2, run.n_bumps.values[2] - 1, 0]
    assert x[-1] == pytest.approx((final - 5.0) / 6.0)


def test_densities_draw_the_pooled_regression_lines(analysed, tmp_path):
    fig = _saved(plots.densities([analysed], path=tmp_path / "d.png"), tmp_path / "d.png")
    for ax, key, label in zip(fig.axes, ("L", "N"), ("ΔL / ΔL^max", "ΔN_push / ΔN_push^max")):
        assert ax.get_xlabel() == label and ax.get_ylabel() == "P"
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
        (line,) = [ln for ln in ax.lines if ln.get_label().startswith("tiny: m =")]
        x, y = line.get_data()
        slope = np.diff(np.log10(y)) / np.diff(np.log10(x))
        assert slope[0] == pytest.approx(float(analysed[f"slope_delta_{key}_pooled"]))


def test_force_densities_on_log_linear_axes(analysed, tmp_path):
    fig = _saved(plots.force_densities(analysed, path=tmp_path / "f.png"), tmp_path / "f.png")
    for ax, comp in zip(fig.axes, ("x", "y")):
        assert ax.get_xlabel() == f"f_R,{comp} / f_R,{comp}^max" and ax.get_ylabel() == "P"
        assert ax.get_xscale() == "linear" and ax.get_yscale() == "log"
        x, y = ax.lines[1].get_data()
        slope = np.diff(np.log(y)) / np.diff(x)
        assert slope[0] == pytest.approx(float(analysed.slope_force_pooled.sel(xy=comp)))
        assert slope[0] < 0


def test_delta_scatter_shows_every_interval_with_pushes(run, analysed, tmp_path):
    fig = _saved(plots.delta_scatter(run, path=tmp_path / "s.png"), tmp_path / "s.png")
    (ax,) = fig.axes
    assert ax.get_xlabel() == "ΔN_push / ΔN_push^max" and ax.get_ylabel() == "ΔL / ΔL^max"
    x, y = ax.lines[0].get_data()
    assert len(x) == int((analysed.delta_N_push > 0).sum())
    assert x.max() == 1.0 and y.max() == 1.0


def test_plot_all_writes_every_figure(run, analysed, tmp_path):
    written = plots.plot_all(run, tmp_path, analysed=analysed)
    assert [p.name for p in written] == list(plots.FIGURES)
    for path in written:
        assert path.read_bytes().startswith(PNG)


def test_a_run_without_ejections_still_plots(tmp_path):
    kinds = np.array([0] * 20)
    kinds[0] = 2
    ds = make_results([kinds], [np.tile([5.0, 6.0], (20, 1))])
    written = plots.plot_all(ds, tmp_path)
    assert len(written) == 6


def test_unknown_realisation_is_refused(run):
    with pytest.raises(JaxdigError, match="realisation = 7: not in the dataset"):
        plots.configuration(run, 7)


def test_an_unwritable_or_unknown_figure_path_is_one_line(run, tmp_path):
    for path, needle in [(tmp_path / "no" / "c.png", "cannot write the figure"),
                         (tmp_path / "c.badext", "badext")]:
        with pytest.raises(JaxdigError) as info:
            plots.configuration(run, 0, path=path)
        message = str(info.value)
        assert message.startswith(f"path = {str(path)!r}: ") and needle in message
        assert "\n" not in message
    assert list(tmp_path.iterdir()) == []


def test_caging_against_pushes_marks_the_papers_totals(tmp_path):
    """normalise=False: x against N_push itself; paper=True marks the
    paper's N_push^tot of a paper scene with a vertical line."""
    from jaxdig.scene import preset

    rng = np.random.default_rng(3)
    kinds, positions = [], []
    for _ in range(2):
        k, p = track(sample_power_law(rng, 0.8, 10, 0.05, 1.0),
                     sample_discrete_power_law(rng, 0.8, 10, 1, 50))
        kinds.append(k)
        positions.append(p)
    ds = make_results(kinds, positions, scene=preset("paper-0.762"))
    fig = _saved(plots.caging([ds], normalise=False, paper=True, path=tmp_path / "c.png"),
                 tmp_path / "c.png")
    (ax,) = fig.axes
    assert ax.get_xlabel() == "N_push"
    marks = [line for line in ax.lines if "the paper's N_push^tot" in line.get_label()]
    assert len(marks) == 1 and marks[0].get_xdata()[0] == 15674.2
    last = ds.n_bumps.values[1] - 1
    pushed = [line for line in ax.lines if line.get_label().startswith("paper-0.762 furthest")]
    assert pushed[0].get_xdata()[-1] == ds.n_push.values[1, last]
