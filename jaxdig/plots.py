"""Figures of digger runs, the paper's kinds (Gao et al., Figs. 7-12).

Every function builds a :class:`matplotlib.figure.Figure` on an Agg canvas
(no pyplot, no display, no global state), returns it and, given ``path``,
saves it there. Functions that compare scenes take a list of datasets; each
accepts results datasets (from :func:`jaxdig.run` / :func:`jaxdig.load`) and
the analysis functions accept analysis datasets too (results are analysed on
the way, with :func:`jaxdig.analysis.analyze`'s defaults).

- :func:`configuration`: the packing before and after, grains to scale,
  relocated grains coloured by the order of their first ejection (red first,
  blue last), displacement lines (relocated red, disturbed grey) and the
  trajectory after each ejection.
- :func:`trajectory`: the relaxed positions after every bump (grey), the
  trajectory after each ejection (green dots, black line), and x against
  N_push / N_push^tot.
- :func:`caging`: x against N_push / N_push^tot for the realisations that end
  nearest to and furthest from their start, per scene.
- :func:`delta_scatter`: Delta L / Delta L^max against Delta N / Delta N^max.
- :func:`densities`: the densities of both, with the pooled regression lines.
- :func:`force_densities`: the densities of f_R / f_R^max on log-linear axes.
- :func:`plot_all` writes all of them for one run.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np
import xarray as xr
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.colors import LinearSegmentedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon, Rectangle
from matplotlib.ticker import NullFormatter

from jaxdig import analysis, results
from jaxdig.errors import JaxdigError

__all__ = ["configuration", "trajectory", "caging", "delta_scatter", "densities",
           "force_densities", "plot_all", "plot_sweep", "FIGURES"]

#: scene colours: the paper's orange, green and blue for 0.762, 0.686, 0.610
SCENE_COLOURS = {"paper-0.762": "tab:orange", "paper-0.686": "tab:green",
                 "paper-0.610": "tab:blue", "paper-0.762-pbc": "black"}
_CYCLE = ("tab:orange", "tab:green", "tab:blue", "black", "tab:purple", "tab:brown",
          "tab:pink", "tab:olive")

#: relocated grains, first ejected to last: red to blue, never white (the
#: undisturbed grains are light grey)
EJECTION_COLOURS = LinearSegmentedColormap.from_list(
    "ejection_order", ["#d62728", "#ff7f0e", "#bcbd22", "#2ca02c", "#17becf", "#1f3fb4"])

#: file names written by :func:`plot_all`
FIGURES = ("configuration.png", "trajectory.png", "caging.png", "delta_L_vs_delta_N.png",
           "densities.png", "force_densities.png")


def _figure(width: float, height: float, ncols: int = 1) -> tuple[Figure, list]:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(1, ncols, i + 1) for i in range(ncols)]
    return fig, axes


def _finish(fig: Figure, path: str | os.PathLike | None, dpi: int = 130) -> Figure:
    if path is not None:
        try:
            fig.savefig(path, dpi=dpi)
        except OSError as exc:
            raise JaxdigError(f"path = {str(path)!r}: cannot write the figure "
                              f"({exc.strerror or exc})") from None
        except ValueError as exc:   # matplotlib: an unknown file format
            raise JaxdigError(f"path = {str(path)!r}: {' '.join(str(exc).split())}") from None
    return fig


def _log_scale(ax, *, x: bool = True, y: bool = True) -> None:
    """Logarithmic axes where the drawn lines hold positive values; otherwise
    the axes stay linear and say that there is nothing to show."""
    has = any(np.any(np.isfinite(a) & (a > 0) & np.isfinite(b) & (b > 0))
              for a, b in (np.asarray(line.get_data(), float) for line in ax.lines)
              if np.size(a))
    if not has:
        ax.text(0.5, 0.5, "no intervals to show", transform=ax.transAxes, ha="center")
        return
    if x:
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
    if y:
        ax.set_yscale("log")
        ax.yaxis.set_minor_formatter(NullFormatter())


def _legend(ax, fontsize: int) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=fontsize)


def _list(datasets) -> list[xr.Dataset]:
    return [datasets] if isinstance(datasets, xr.Dataset) else list(datasets)


def _analyses(datasets) -> list[xr.Dataset]:
    return [ds if ds.attrs.get("jaxdig_kind") == "analysis" else analysis.analyze(ds)
            for ds in _list(datasets)]


def _scene_label(ds: xr.Dataset) -> str:
    if "scene_name" in ds.attrs:
        return str(ds.attrs["scene_name"])
    return results.scene_of(ds).name


def _colour(label: str, i: int) -> str:
    return SCENE_COLOURS.get(label, _CYCLE[i % len(_CYCLE)])


def _realisation_index(ds: xr.Dataset, realisation: int | None) -> int:
    labels = list(ds["realisation"].values)
    if realisation is None:
        return 0
    if realisation not in labels:
        raise JaxdigError(f"realisation = {realisation}: not in the dataset (has "
                          f"{labels[0]} to {labels[-1]})")
    return labels.index(realisation)


# --------------------------------------------------------------------------
# configuration and trajectories
# --------------------------------------------------------------------------

def _ejection_order(ds: xr.Dataset, r: int) -> np.ndarray:
    """[N] rank of each grain's first ejection (0 first), -1 if never ejected."""
    grains = ds["ejected_grains"].transpose("realisation", "bump", "slot").values[r].ravel()
    n_grains = ds.sizes["grain"]
    order = np.full(n_grains, -1)
    seen = grains[grains >= 0]
    if seen.size:
        first, where = np.unique(seen, return_index=True)
        order[first[np.argsort(where)]] = np.arange(first.size)
    return order


def _draw_digger(ax, centre, scene, colour="0.3"):
    radius = scene.digger.diameter / 2.0
    ax.add_patch(Circle(centre, radius, facecolor=colour, edgecolor="black", alpha=0.55,
                        zorder=3))
    s = scene.digger.recess
    if s > 0:
        e = np.array(scene.heading_vector)
        p = np.array([-e[1], e[0]])
        corners = [centre + a * e + b * p for a, b in
                   ((radius - s, -s / 2), (radius, -s / 2), (radius, s / 2), (radius - s, s / 2))]
        ax.add_patch(Polygon(corners, closed=True, facecolor="white", edgecolor="black",
                             zorder=4))


def _wrap(positions, box):
    return np.mod(positions, box)


def configuration(ds: xr.Dataset, realisation: int | None = None, *,
                  path: str | os.PathLike | None = None) -> Figure:
    """The packing before (initial, as generated) and after (final) one
    realisation, drawn to scale (paper Figs. 7 and 11).

    Relocated grains (ejected at least once) are coloured by the order of
    their first ejection, red first to blue last; the others are grey. The
    "after" panel draws each grain's centre-to-centre displacement (minimum
    image under periodic boundaries): red for relocated grains, dark grey for
    merely disturbed ones; and the trajectory after each ejection (green dots
    joined by a black line).
    """
    r = _realisation_index(ds, realisation)
    scene = results.scene_of(ds)
    box = np.array(scene.box)
    first = ds["initial_positions"].values[r]
    last = ds["final_positions"].values[r]
    diam = ds["diameters"].values[r]
    order = _ejection_order(ds, r)
    relocated = order >= 0
    cmap = EJECTION_COLOURS
    span = max(int(order.max(initial=0)), 1)
    face = np.where(relocated[:, None], cmap(np.clip(order, 0, None) / span), (0.82, 0.82, 0.82, 1))

    fig, axes = _figure(10.5, 4.6, 2)
    ev = analysis.events(ds)
    for ax, pos, digger, title in (
            (axes[0], first, ds["initial_digger_position"].values[r], "before"),
            (axes[1], last, ds["final_digger_position"].values[r], "after")):
        shown = _wrap(pos, box) if scene.periodic else pos
        grains = PatchCollection([Circle(c, d / 2) for c, d in zip(shown, diam)],
                                 facecolors=face, edgecolors="0.25", linewidths=0.4, zorder=2)
        ax.add_collection(grains)
        centre = _wrap(digger, box) if scene.periodic else digger
        _draw_digger(ax, centre, scene)
        ax.add_patch(Rectangle((0, 0), box[0], box[1], fill=False, edgecolor="black",
                               linewidth=1.2 if not scene.periodic else 0.8,
                               linestyle="-" if not scene.periodic else "--", zorder=5))
        ax.set_xlim(-0.5, box[0] + 0.5)
        ax.set_ylim(-0.5, box[1] + 0.5)
        ax.set_aspect("equal")
        ax.set_xlabel("x [d_s]")
        ax.set_ylabel("y [d_s]")
        ax.set_title(f"{title} ({scene.name}, realisation {int(ds['realisation'].values[r])})")
    step = last - first
    if scene.periodic:
        step = step - box * np.round(step / box)
    segments = np.stack([first, first + step], axis=1)
    colours = np.where(relocated[:, None], np.array([[0.85, 0.1, 0.1, 1]]),
                       np.array([[0.3, 0.3, 0.3, 1]]))
    axes[1].add_collection(LineCollection(segments, colors=colours, linewidths=1.0, zorder=6))
    track = ev["event_position"].values[r]
    track = track[np.isfinite(track[:, 0])]
    start = ds["digger_position"].values[r, 0]
    track = np.vstack([start, track])
    axes[1].plot(track[:, 0], track[:, 1], "-", color="black", linewidth=1.0, zorder=7)
    axes[1].plot(track[1:, 0], track[1:, 1], "o", color="tab:green", markersize=3.5, zorder=8)
    if relocated.any():
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize
        bar = fig.colorbar(ScalarMappable(Normalize(1, span + 1), cmap), ax=axes, shrink=0.8)
        bar.set_ticks(np.unique(np.linspace(1, span + 1, min(span + 1, 6)).round()))
        bar.set_label("ejection order")
    return _finish(fig, path)


def trajectory(ds: xr.Dataset, realisation: int | None = None, *,
               path: str | os.PathLike | None = None) -> Figure:
    """The digger's relaxed positions after every bump (grey) and the
    trajectory after each ejection (green dots joined by a black line), and
    the x component against N_push / N_push^tot (paper Fig. 9a, b). An
    automated run (docs/model.md §5.3) colours the positions by the heading
    Theta of their bump and adds Theta against N_push / N_push^tot. With
    several diggers (docs/model.md §5.4) one track per digger, in its own
    colour, and each digger's x against its own N_push."""
    if "digger" in ds.dims:
        return _trajectories(ds, realisation, path)
    r = _realisation_index(ds, realisation)
    valid = results.valid_bumps(ds).values[r]
    pos = ds["digger_position"].values[r][valid]
    n_push = ds["n_push"].values[r][valid].astype(float)
    total = max(float(ds["n_push_total"].values[r]), 1.0)
    kind = ds["bump_kind"].values[r][valid]
    event = kind == results.BUMP_EJECTION
    theta = ds["heading_angle"].values[r][valid] if "heading_angle" in ds else None
    if theta is None:
        fig, (ax, bx) = _figure(10.0, 4.2, 2)
        ax.plot(pos[:, 0], pos[:, 1], ".", color="0.6", markersize=3, label="after each bump")
    else:
        fig, (ax, bx, cx) = _figure(14.0, 4.2, 3)
        dots = ax.scatter(pos[:, 0], pos[:, 1], c=theta, cmap="coolwarm", vmin=-90, vmax=90,
                          s=4, label="after each bump (colour: Theta)")
        fig.colorbar(dots, ax=ax, shrink=0.8).set_label("Theta [degrees]")
        cx.plot(n_push / total, theta, ".", color="0.4", markersize=2)
        cx.plot(n_push[event] / total, theta[event], "o", color="tab:green", markersize=4)
        cx.set_xlabel("N_push / N_push^tot")
        cx.set_ylabel("Theta [degrees]")
        cx.set_ylim(-95, 95)
    track = np.vstack([pos[:1], pos[event]])
    ax.plot(track[:, 0], track[:, 1], "-", color="black", linewidth=1)
    ax.plot(pos[event, 0], pos[event, 1], "o", color="tab:green", markersize=4,
            label="after each ejection")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [d_s]")
    ax.set_ylabel("y [d_s]")
    _legend(ax, 8)
    bx.plot(n_push / total, pos[:, 0], "-", color="0.6", linewidth=0.8)
    bx.plot(n_push[event] / total, pos[event, 0], "o", color="tab:green", markersize=4)
    bx.set_xlabel("N_push / N_push^tot")
    bx.set_ylabel("x [d_s]")
    fig.suptitle(f"{_scene_label(ds)}, realisation {int(ds['realisation'].values[r])}")
    return _finish(fig, path)


def _trajectories(ds: xr.Dataset, realisation, path) -> Figure:
    """:func:`trajectory` of several diggers: each digger's relaxed positions
    after every bump (small dots) and its track through its ejections
    (circles joined by a line), in one colour per digger; its start is a
    cross. Beside it each digger's x against N_push / N_push^tot (its own)."""
    r = _realisation_index(ds, realisation)
    valid = results.valid_bumps(ds).values[r]
    fig, (ax, bx) = _figure(10.0, 4.2, 2)
    for k in range(ds.sizes["digger"]):
        colour = _CYCLE[k % len(_CYCLE)]
        pos = ds["digger_position"].values[r][valid][:, k]
        n_push = ds["n_push"].values[r][valid][:, k].astype(float)
        total = max(float(ds["n_push_total"].values[r, k]), 1.0)
        event = ds["bump_kind"].values[r][valid][:, k] == results.BUMP_EJECTION
        ax.plot(pos[:, 0], pos[:, 1], ".", color=colour, alpha=0.35, markersize=2)
        track = np.vstack([pos[:1], pos[event]])
        ax.plot(track[:, 0], track[:, 1], "-", color=colour, linewidth=1)
        ax.plot(pos[event, 0], pos[event, 1], "o", color=colour, markersize=3,
                label=f"digger {k}: {int(np.sum(ds['n_eject_total'].values[r, k]))} ejected")
        ax.plot(pos[:1, 0], pos[:1, 1], "x", color="black", markersize=6)
        bx.plot(n_push / total, pos[:, 0], "-", color=colour, linewidth=0.8)
        bx.plot(n_push[event] / total, pos[event, 0], "o", color=colour, markersize=3)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [d_s]")
    ax.set_ylabel("y [d_s]")
    _legend(ax, 8)
    bx.set_xlabel("N_push / N_push^tot (each digger's own)")
    bx.set_ylabel("x [d_s]")
    fig.suptitle(f"{_scene_label(ds)}, realisation {int(ds['realisation'].values[r])}, "
                 f"{ds.sizes['digger']} diggers")
    return _finish(fig, path)


def caging(datasets: xr.Dataset | Sequence[xr.Dataset], *, normalise: bool = True,
           paper: bool = False, path: str | os.PathLike | None = None) -> Figure:
    """x - x_0 (in D_d) against N_push / N_push^tot (``normalise``, paper
    Fig. 8c) or against N_push itself for the realisations that end nearest
    to (squares, dashed) and furthest from (triangles, solid) their start,
    one colour per scene. Markers sit at the ejection events; the line runs
    through every relaxed position. ``paper``: with N_push itself, a dotted
    vertical line at each scene's N_push^tot of the paper's Table I (scenes
    named as its presets)."""
    fig, (ax,) = _figure(6.4, 4.4)
    for i, ds in enumerate(_list(datasets)):
        label = _scene_label(ds)
        colour = _colour(label, i)
        d_d = results.scene_of(ds).digger.diameter
        valid = results.valid_bumps(ds).values
        pos = ds["digger_position"].transpose("realisation", "bump", "xy").values
        last = np.take_along_axis(pos, (ds["n_bumps"].values - 1).clip(0)[:, None, None]
                                  .repeat(2, axis=2), axis=1)[:, 0]
        reach = np.hypot(*(last - pos[:, 0]).T)
        picks = [("nearest", int(np.nanargmin(reach)), "s", "--"),
                 ("furthest", int(np.nanargmax(reach)), "^", "-")]
        for name, r, marker, style in picks:
            ok = valid[r]
            x = (pos[r, ok, 0] - pos[r, 0, 0]) / d_d
            n_push = ds["n_push"].values[r, ok].astype(float)
            frac = n_push / max(float(ds["n_push_total"].values[r]), 1.0) if normalise else n_push
            event = ds["bump_kind"].values[r, ok] == results.BUMP_EJECTION
            ax.plot(frac, x, style, color=colour, linewidth=1,
                    label=f"{label} {name} (r={int(ds['realisation'].values[r])})")
            ax.plot(frac[event], x[event], marker, color=colour, markersize=4,
                    markerfacecolor="none")
        row = analysis.PAPER_TABLE_I.get(label) or analysis.PAPER_EXPERIMENT_ROWS.get(label)
        if paper and not normalise and row is not None:
            ax.axvline(row["n_push_total"][0], color=colour, linestyle=":", linewidth=1.2,
                       label=f"{label}: the paper's N_push^tot")
    ax.set_xlabel("N_push / N_push^tot" if normalise else "N_push")
    ax.set_ylabel("(x - x_0) / D_d")
    _legend(ax, 7)
    return _finish(fig, path)


# --------------------------------------------------------------------------
# statistics
# --------------------------------------------------------------------------

def delta_scatter(datasets, *, path: str | os.PathLike | None = None) -> Figure:
    """Delta L / Delta L^max against Delta N_push / Delta N_push^max, every
    interval of every realisation, log-log (paper Fig. 12a); intervals without
    a push are left out."""
    fig, (ax,) = _figure(5.4, 4.4)
    for i, a in enumerate(_analyses(datasets)):
        label = str(a.attrs["scene_name"])
        x = (a["delta_N_push"] / a["delta_N_max"]).values.ravel()
        y = (a["delta_L"] / a["delta_L_max"]).values.ravel()
        ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
        ax.plot(x[ok], y[ok], "o", color=_colour(label, i), markersize=3.5, alpha=0.7,
                label=f"{label} ({int(ok.sum())} intervals)")
    _log_scale(ax)
    ax.set_xlabel("ΔN_push / ΔN_push^max")
    ax.set_ylabel("ΔL / ΔL^max")
    _legend(ax, 8)
    return _finish(fig, path)


def densities(datasets, *, path: str | os.PathLike | None = None) -> Figure:
    """The densities of Delta L / Delta L^max (left) and Delta N / Delta N^max
    (right) on the paper's logarithmic bins, log-log (paper Fig. 12b, c). Per
    scene: the realisations with the smallest (squares) and the largest
    (triangles) slope and the pooled regression line through both; the other
    realisations as small dots."""
    fig, axes = _figure(10.0, 4.2, 2)
    for i, a in enumerate(_analyses(datasets)):
        label = str(a.attrs["scene_name"])
        colour = _colour(label, i)
        for ax, key in zip(axes, ("L", "N")):
            centre = a[f"bin_{key}"].values
            dens = a[f"density_delta_{key}"].values
            rows = [int(np.flatnonzero(a["realisation"].values == r)[0]) if r >= 0 else -1
                    for r in a[f"pooled_realisations_{key}"].values]
            for r in range(dens.shape[0]):
                if r not in rows:
                    ax.plot(centre, dens[r], ".", color=colour, alpha=0.35, markersize=3)
            for r, marker in zip(rows, ("s", "^")):
                if r >= 0:
                    ax.plot(centre, dens[r], marker, color=colour, markerfacecolor="none",
                            markersize=5)
            slope = float(a[f"slope_delta_{key}_pooled"])
            if np.isfinite(slope):
                c = float(a[f"intercept_delta_{key}_pooled"])
                used = np.isfinite(dens[[r for r in rows if r >= 0]]).any(axis=0)
                xs = centre[used]
                line = np.array([xs.min(), xs.max()])
                ax.plot(line, 10 ** (c + slope * np.log10(line)), "-", color=colour,
                        label=f"{label}: m = {slope:.2f}")
            else:
                ax.plot([], [], "-", color=colour, label=f"{label}: no slope")
    for ax, what in zip(axes, ("ΔL / ΔL^max", "ΔN_push / ΔN_push^max")):
        _log_scale(ax)
        ax.set_xlabel(what)
        ax.set_ylabel("P")
        _legend(ax, 8)
    return _finish(fig, path)


def force_densities(datasets, *, path: str | os.PathLike | None = None) -> Figure:
    """The densities of f_R / f_R^max along x (left) and y (right), all
    realisations of a scene pooled, on log-linear axes with the fitted lines
    ln P = c + m f / f^max (paper Fig. 8)."""
    fig, axes = _figure(10.0, 4.2, 2)
    for i, a in enumerate(_analyses(datasets)):
        label = str(a.attrs["scene_name"])
        colour = _colour(label, i)
        centre = a["force_bin"].values
        for ax, comp, marker in zip(axes, ("x", "y"), ("o", "^")):
            dens = a["density_force_pooled"].sel(xy=comp).values
            ax.plot(centre, dens, marker, color=colour, markerfacecolor="none", markersize=5)
            slope = float(a["slope_force_pooled"].sel(xy=comp))
            if np.isfinite(slope):
                c = float(a["intercept_force_pooled"].sel(xy=comp))
                xs = centre[np.isfinite(dens)]
                line = np.array([xs.min(), xs.max()])
                ax.plot(line, np.exp(c + slope * line), "-", color=colour,
                        label=f"{label}: slope {slope:.2f}")
    for ax, comp in zip(axes, ("x", "y")):
        _log_scale(ax, x=False)
        ax.set_xlabel(f"f_R,{comp} / f_R,{comp}^max")
        ax.set_ylabel("P")
        _legend(ax, 8)
    return _finish(fig, path)


# --------------------------------------------------------------------------
# all of them
# --------------------------------------------------------------------------

def plot_all(ds: xr.Dataset, out_dir: str | os.PathLike, *, analysed: xr.Dataset | None = None,
             realisation: int | None = None, dpi: int = 130) -> list[Path]:
    """Write the six figures of one run into ``out_dir`` (names in
    :data:`FIGURES`); the configuration and trajectory figures show
    ``realisation`` (default: the one that travelled furthest).

    Returns:
      The paths written.
    """
    out = Path(out_dir)
    if "digger" in ds.dims:
        # several diggers (docs/model.md §5.4): their tracks; the analysis
        # and its figures are the one-digger scene's
        if realisation is None:
            travel = np.nansum(ds["travel"].values, axis=1)
            realisation = int(ds["realisation"].values[int(np.nanargmax(travel))])
        return [_finish(trajectory(ds, realisation), out / "trajectory.png", dpi) and
                out / "trajectory.png"]
    a = analysed if analysed is not None else analysis.analyze(ds)
    if realisation is None:
        realisation = int(ds["realisation"].values[int(np.nanargmax(ds["travel"].values))])
    figures = (lambda: configuration(ds, realisation), lambda: trajectory(ds, realisation),
               lambda: caging(ds), lambda: delta_scatter(a), lambda: densities(a),
               lambda: force_densities(a))
    written = []
    for name, make in zip(FIGURES, figures):
        written.append(_finish(make(), out / name, dpi) and out / name)
    return written


#: the statistics :func:`plot_sweep` draws: variable of the sweep dataset
#: (``_mean`` with its ``_sd`` as error bar) and axis label
SWEEP_STATISTICS = (("n_eject_total", "$N_{eject}^{tot}$"), ("n_push_total", "$N_{push}^{tot}$"),
                    ("delta_L_max", r"$\Delta L^{max}$ ($D_d$)"),
                    ("delta_N_max", r"$\Delta N_{push}^{max}$"))


def plot_sweep(sweep: xr.Dataset, out_dir: str | os.PathLike) -> list[Path]:
    """For each swept field of a sweep dataset (:func:`jaxdig.load_sweep`),
    ``sweep_<field>.png``: N_eject^tot, N_push^tot, Delta L^max and
    Delta N_push^max (mean and sample sd over the realisations) against the
    field, one line per combination of the other swept fields. Returns the
    files written."""
    import json

    spec = json.loads(sweep.attrs["sweep_json"])
    fields = list(spec["vary"])
    out_dir = Path(out_dir)
    written = []
    zipped = sweep.attrs.get("sweep_mode") == "zip"
    for name in fields:
        fig, axes = _figure(11.0, 2.9, ncols=len(SWEEP_STATISTICS))
        if zipped:
            lines = [("", sweep.sortby(name))]
            x_of = lambda d: np.asarray(d[name].values, float)
        else:
            others = [f for f in fields if f != name]
            stacked = sweep.stack(line=others) if others else sweep.expand_dims(line=[0])
            lines = [((", ".join(f"{o} = {v}" for o, v in zip(others, np.atleast_1d(key)))
                       if others else ""), stacked.isel(line=i))
                     for i, key in enumerate(stacked.line.values)]
            x_of = lambda d: np.asarray(sweep[name].values, float)
        for ax, (var, label) in zip(axes, SWEEP_STATISTICS):
            for i, (tag, d) in enumerate(lines):
                mean = np.asarray(d[f"{var}_mean"].values, float)
                sd = np.asarray(d[f"{var}_sd"].values, float)
                ax.errorbar(x_of(d), mean, yerr=sd, marker="o", ms=4, capsize=3,
                            color=_CYCLE[i % len(_CYCLE)], label=tag or None)
            ax.set_xlabel(name)
            ax.set_ylabel(label)
        if any(tag for tag, _ in lines):
            _legend(axes[0], 7)
        fig.suptitle(f"sweep {spec.get('name', '')}: {spec['realisations']} realisations a "
                     f"point, seed {spec['seed']}", fontsize=9)
        path = out_dir / f"sweep_{name}.png"
        _finish(fig, path)
        written.append(path)
    return written
