"""Table I (docs/model.md §7): analyses reduced to its columns, rendered beside the
paper's rows, and each column compared with the paper's in combined
standard errors."""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np
import xarray as xr

from jaxdig import results
from jaxdig.analysis.observables import analyze
from jaxdig.errors import JaxdigError
from jaxdig.scene import SceneError

__all__ = ["PAPER_TABLE_I", "PAPER_REALISATIONS", "PAPER_EXPERIMENT_ROWS", "PAPER_FORCE_SLOPES", "COMPARED", "table", "render_table", "paper_comparison", "render_comparison"]

#: The simulation rows of the paper's Table I (docs/model.md §7): (mean, sd) pairs and
#: (mean, sd, pooled) for the slopes; sd None where the paper gives none.
PAPER_TABLE_I: dict[str, dict[str, Any]] = {
    "paper-0.762": {"label": "0.762 walls", "n_eject_total": (50.0, None),
                    "n_push_total": (15674.2, 5450.0), "delta_L_max": (0.10, 0.01),
                    "delta_N_max": (2668.7, 2058.1), "m_delta_L": (-0.81, 0.19, -0.77),
                    "m_delta_N": (-0.86, 0.11, -0.88)},
    "paper-0.762-pbc": {"label": "0.762 PBC", "n_eject_total": (23.7, 3.0),
                        "n_push_total": (7796.7, 1152.8), "delta_L_max": (0.17, 0.04),
                        "delta_N_max": (1341.1, 701.2), "m_delta_L": (-0.85, 0.16, -0.78),
                        "m_delta_N": (-0.73, 0.20, -0.93)},
    "paper-0.686": {"label": "0.686 walls", "n_eject_total": (26.4, 2.8),
                    "n_push_total": (8693.8, 869.4), "delta_L_max": (0.25, 0.03),
                    "delta_N_max": (1261.5, 438.6), "m_delta_L": (-0.87, 0.17, -0.73),
                    "m_delta_N": (-0.75, 0.10, -0.81)},
    "paper-0.610": {"label": "0.610 walls", "n_eject_total": (20.1, 2.5),
                    "n_push_total": (4446.8, 802.2), "delta_L_max": (0.24, 0.02),
                    "delta_N_max": (754.4, 249.5), "m_delta_L": (-0.88, 0.09, -0.91),
                    "m_delta_N": (-0.79, 0.09, -0.84)},
}
PAPER_REALISATIONS = 10
#: The experimental rows of the paper's Table I (its automated laboratory
#: digger, 3 realisations each), beside which the automated presets
#: (docs/model.md §5.3) are shown; same layout, with their own realisations.
PAPER_EXPERIMENT_ROWS: dict[str, dict[str, Any]] = {
    "automated-0.762": {"label": "0.762 automated", "n_eject_total": (50.0, None),
                        "n_push_total": (105333.3, 39570.1), "delta_L_max": (0.21, 0.02),
                        "delta_N_max": (14351.9, 4100.7), "m_delta_L": (-0.59, 0.13, -0.67),
                        "m_delta_N": (-1.17, 0.06, -1.15)},
    "automated-0.686": {"label": "0.686 automated", "n_eject_total": (49.0, 1.4),
                        "n_push_total": (55670.4, 14820.1), "delta_L_max": (0.33, 0.01),
                        "delta_N_max": (10955.6, 1726.0), "m_delta_L": (-0.69, 0.08, -0.64),
                        "m_delta_N": (-1.20, 0.18, -1.16)},
    "automated-0.610": {"label": "0.610 automated", "n_eject_total": (35.0, 2.2),
                        "n_push_total": (19314.8, 7731.3), "delta_L_max": (0.30, 0.06),
                        "delta_N_max": (4707.4, 1960.4), "m_delta_L": (-1.02, 0.46, -0.86),
                        "m_delta_N": (-1.40, 0.24, -1.27)},
}
PAPER_EXPERIMENT_REALISATIONS = 3
#: the paper's log-linear slopes of the density of f_R / f_R^max along x and
#: y (its Fig. 7: phi 0.762 with walls, after about (D_d / d_L)^2 = 49
#: relocations; docs/model.md §6), by Table I row
PAPER_FORCE_SLOPES: dict[str, tuple[float, float]] = {"paper-0.762": (-3.25, -3.46)}


# ==========================================================================
# Table I
# ==========================================================================

def _mean_sd(values) -> tuple[float, float]:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else math.nan


def _as_analysis(ds: xr.Dataset, options: Mapping[str, Any]) -> xr.Dataset:
    if ds.attrs.get("jaxdig_kind") == "analysis":
        return ds
    return analyze(ds, **options)


def table(datasets: Sequence[xr.Dataset] | Mapping[str, xr.Dataset],
          **options) -> xr.Dataset:
    """Table I's columns for any number of scenes.

    Args:
      datasets: results or analysis datasets, one per scene (a mapping gives
        the row labels; otherwise the scene names label the rows, numbered
        when repeated).
      **options: passed to :func:`analyze` for results datasets.

    Returns:
      A dataset over ``scene``: ``realisations``; mean and sample standard
      deviation (``_mean``, ``_sd``) over realisations of ``n_eject_total``,
      ``n_push_total``, ``delta_L_max`` (in D_d), ``delta_N_max``,
      ``m_delta_L`` and ``m_delta_N`` (the paper's slopes; realisations
      without a slope are left out and ``m_*_count`` says how many remain),
      the pooled slopes ``m_delta_L_pooled``, ``m_delta_N_pooled``, the MLE
      exponents on all realisations ``alpha_delta_L``, ``alpha_delta_N``
      with their intervals (``_low``, ``_high``), the pooled log-linear
      slopes of the resistance force's densities ``f_R_slope`` (``xy``; from
      the pushes :func:`analyze`'s ``force_until_ejections`` keeps); and the
      paper's values as ``paper_*`` (NaN for scenes that are not in Table I,
      and for the force slopes of rows its Fig. 7 does not show): its
      simulation rows for the paper presets, its experimental rows for the
      automated ones (``paper_source`` says which, ``paper_realisations``
      how many realisations it averaged).
    """
    if isinstance(datasets, xr.Dataset):
        raise JaxdigError("datasets: must be a list (or a mapping) of datasets, one per scene, "
                          "got one dataset")
    items = list(datasets.values() if isinstance(datasets, Mapping) else datasets)
    for ds in items:
        if not isinstance(ds, xr.Dataset):
            raise JaxdigError(f"datasets: each must be a jaxdig results or analysis dataset, "
                              f"got {type(ds).__name__}")
    if isinstance(datasets, Mapping):
        labels = [str(k) for k in datasets]
    else:
        names = []
        for ds in items:
            names.append(ds.attrs.get("scene_name") or _scene_name(ds))
        labels = []
        for i, name in enumerate(names):
            repeats = names[:i].count(name)
            labels.append(name if repeats == 0 else f"{name}#{repeats + 1}")
    if not items:
        raise JaxdigError("table: no datasets given")
    analyses = [_as_analysis(ds, options) for ds in items]
    rows: dict[str, list] = {}

    def put(name, value):
        rows.setdefault(name, []).append(value)

    for a in analyses:
        d_d = float(a.attrs["digger_diameter"])
        put("scene_name", str(a.attrs.get("scene_name", "")))
        put("realisations", int(a.sizes["realisation"]))
        for col, values in (("n_eject_total", a["n_eject_total"].values),
                            ("n_push_total", a["n_push_total"].values),
                            ("delta_L_max", a["delta_L_max"].values / d_d),
                            ("delta_N_max", a["delta_N_max"].values),
                            ("m_delta_L", a["slope_delta_L"].values),
                            ("m_delta_N", a["slope_delta_N"].values)):
            mean, sd = _mean_sd(values)
            put(f"{col}_mean", mean)
            put(f"{col}_sd", sd)
        for key in ("L", "N"):
            put(f"m_delta_{key}_count", int(np.isfinite(a[f"slope_delta_{key}"].values).sum()))
            put(f"m_delta_{key}_pooled", float(a[f"slope_delta_{key}_pooled"]))
            put(f"alpha_delta_{key}", float(a[f"alpha_delta_{key}_all"]))
            low, high = a[f"alpha_delta_{key}_all_ci"].values
            put(f"alpha_delta_{key}_low", float(low))
            put(f"alpha_delta_{key}_high", float(high))
        put("f_R_slope", [float(v) for v in a["slope_force_pooled"].values])
        name = str(a.attrs.get("scene_name", ""))
        put("paper_f_R_slope", list(PAPER_FORCE_SLOPES.get(name, (math.nan, math.nan))))
        experiment = name in PAPER_EXPERIMENT_ROWS
        paper = PAPER_EXPERIMENT_ROWS[name] if experiment else PAPER_TABLE_I.get(name, {})
        put("paper_realisations", PAPER_EXPERIMENT_REALISATIONS if experiment
            else PAPER_REALISATIONS)
        put("paper_source", "experiment" if experiment else "paper")
        for col in ("n_eject_total", "n_push_total", "delta_L_max", "delta_N_max",
                    "m_delta_L", "m_delta_N"):
            value = paper.get(col, (None, None, None))
            put(f"paper_{col}_mean", math.nan if value[0] is None else value[0])
            put(f"paper_{col}_sd", math.nan if value[1] is None else value[1])
            if col.startswith("m_"):
                put(f"paper_{col}_pooled", value[2] if len(value) > 2 and value[2] is not None
                    else math.nan)

    units = {"delta_L_max_mean": "D_d", "delta_L_max_sd": "D_d",
             "paper_delta_L_max_mean": "D_d", "paper_delta_L_max_sd": "D_d"}
    data = {}
    for name, values in rows.items():
        dims = ("scene", "xy") if name.endswith("f_R_slope") else ("scene",)
        data[name] = (dims, np.array(values), {} if name == "paper_source"
                      else {"units": units.get(name, "1")})
    out = xr.Dataset(data, coords={"scene": ("scene", np.array(labels)), "xy": ["x", "y"]})
    out.attrs = {"jaxdig_kind": "table", "sd": "sample standard deviation (ddof 1)",
                 "paper_realisations": PAPER_REALISATIONS}
    return out


def _scene_name(ds: xr.Dataset) -> str:
    try:
        return results.scene_of(ds).name
    except (JaxdigError, SceneError):
        return "unknown"


def _pm(mean, sd, digits, suffix=""):
    if not np.isfinite(mean):
        return "-"
    text = f"{mean:.{digits}f}"
    if np.isfinite(sd):
        text += f" ± {sd:.{digits}f}"
    return text + suffix


def _slope_cell(mean, sd, pooled):
    text = _pm(mean, sd, 2)
    if np.isfinite(pooled):
        text += f" ({pooled:.2f})"
    return text


def _alpha_cell(alpha, low, high):
    if not np.isfinite(alpha):
        return "-"
    if np.isfinite(low) and np.isfinite(high):
        return f"{alpha:.2f} [{low:.2f}, {high:.2f}]"
    return f"{alpha:.2f}"


_HEADERS = ("scene", "source", "R", "N_eject^tot", "N_push^tot", "ΔL^max", "ΔN_push^max",
            "m_ΔL", "m_ΔN", "α_ΔL (MLE)", "α_ΔN (MLE)")


def _table_rows(tab: xr.Dataset, paper: bool) -> list[tuple[str, ...]]:
    rows = []
    for i, label in enumerate(tab["scene"].values):
        v = {name: tab[name].values[i] for name in tab.data_vars}
        rows.append((str(label), "jaxdig", str(int(v["realisations"])),
                     _pm(v["n_eject_total_mean"], v["n_eject_total_sd"], 1),
                     _pm(v["n_push_total_mean"], v["n_push_total_sd"], 1),
                     _pm(v["delta_L_max_mean"], v["delta_L_max_sd"], 2, " D_d"),
                     _pm(v["delta_N_max_mean"], v["delta_N_max_sd"], 1),
                     _slope_cell(v["m_delta_L_mean"], v["m_delta_L_sd"], v["m_delta_L_pooled"]),
                     _slope_cell(v["m_delta_N_mean"], v["m_delta_N_sd"], v["m_delta_N_pooled"]),
                     _alpha_cell(v["alpha_delta_L"], v["alpha_delta_L_low"],
                                 v["alpha_delta_L_high"]),
                     _alpha_cell(v["alpha_delta_N"], v["alpha_delta_N_low"],
                                 v["alpha_delta_N_high"])))
        if paper and np.isfinite(v["paper_n_push_total_mean"]):
            eject = (f"{v['paper_n_eject_total_mean']:.0f}" if not
                     np.isfinite(v["paper_n_eject_total_sd"]) else
                     _pm(v["paper_n_eject_total_mean"], v["paper_n_eject_total_sd"], 1))
            rows.append((str(label), str(v.get("paper_source", "paper")),
                         str(int(v.get("paper_realisations", PAPER_REALISATIONS))), eject,
                         _pm(v["paper_n_push_total_mean"], v["paper_n_push_total_sd"], 1),
                         _pm(v["paper_delta_L_max_mean"], v["paper_delta_L_max_sd"], 2, " D_d"),
                         _pm(v["paper_delta_N_max_mean"], v["paper_delta_N_max_sd"], 1),
                         _slope_cell(v["paper_m_delta_L_mean"], v["paper_m_delta_L_sd"],
                                     v["paper_m_delta_L_pooled"]),
                         _slope_cell(v["paper_m_delta_N_mean"], v["paper_m_delta_N_sd"],
                                     v["paper_m_delta_N_pooled"]),
                         "-", "-"))
    return rows


def render_table(tab: xr.Dataset, *, markdown: bool = True, paper: bool = True) -> str:
    """Table I as text: Markdown (default) or aligned plain columns.

    Each scene's row (mean ± sample sd over realisations; the pooled slope in
    parentheses; the MLE exponents on all realisations with their bootstrap
    interval; the paper's m corresponds to -α) is followed, for the paper's
    four scenes, by the paper's row when ``paper`` is true.
    """
    if not isinstance(tab, xr.Dataset) or tab.attrs.get("jaxdig_kind") != "table":
        kind = tab.attrs.get("jaxdig_kind") if isinstance(tab, xr.Dataset) else type(tab).__name__
        raise JaxdigError(f"tab: must be the dataset of analysis.table(...), got {kind!r}")
    rows = _table_rows(tab, paper)
    if markdown:
        lines = ["| " + " | ".join(_HEADERS) + " |",
                 "| " + " | ".join("---" for _ in _HEADERS) + " |"]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        return "\n".join(lines) + "\n"
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(_HEADERS)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*_HEADERS).rstrip(), fmt.format(*("-" * w for w in widths)).rstrip()]
    lines += [fmt.format(*row).rstrip() for row in rows]
    return "\n".join(lines) + "\n"


#: Table I's columns that have error bars, in order, with their headers
COMPARED = (("n_eject_total", "N_eject^tot"), ("n_push_total", "N_push^tot"),
            ("delta_L_max", "ΔL^max (D_d)"), ("delta_N_max", "ΔN_push^max"),
            ("m_delta_L", "m_ΔL"), ("m_delta_N", "m_ΔN"))


def paper_comparison(tab: xr.Dataset) -> xr.Dataset:
    """Each scene of a :func:`table` against the paper's Table I, column by
    column.

    For every column of :data:`COMPARED`: the difference of the means in
    units of the combined standard error of the two means, ``z = (m_ours -
    m_paper) / sqrt(sd_ours^2 / R_ours + sd_paper^2 / R_paper)`` (the paper
    has ``R_paper`` = 10 realisations; a column without a paper sd, such as
    the walled 0.762 row's N_eject^tot of exactly 50, uses ours alone), and
    whether our mean lies within the paper's error bar, ``|m_ours - m_paper|
    <= sd_paper`` (without a paper sd: equal to its value). The pooled
    slopes have no error bars; both values are kept. Scenes not in Table I
    are NaN.

    Returns:
      A dataset over ``(scene, column)``: ``ours_mean``, ``ours_sd``,
      ``paper_mean``, ``paper_sd``, ``z``, ``within``; over ``scene``:
      ``within_count`` (columns within the paper's error bars),
      ``m_delta_L_pooled``, ``m_delta_N_pooled``, ``paper_m_delta_L_pooled``,
      ``paper_m_delta_N_pooled``; over ``(scene, xy)``: the resistance
      force's slopes ``f_R_slope`` and ``paper_f_R_slope`` (no error bars:
      both values kept).
    """
    if not isinstance(tab, xr.Dataset) or tab.attrs.get("jaxdig_kind") != "table":
        kind = tab.attrs.get("jaxdig_kind") if isinstance(tab, xr.Dataset) else type(tab).__name__
        raise JaxdigError(f"tab: must be the dataset of analysis.table(...), got {kind!r}")
    cols = [c for c, _ in COMPARED]
    get = lambda pre, suf: np.stack([tab[f"{pre}{c}_{suf}"].values.astype(float) for c in cols], 1)
    om, osd = get("", "mean"), get("", "sd")
    pm, psd = get("paper_", "mean"), get("paper_", "sd")
    r_ours = tab["realisations"].values.astype(float)[:, None]
    r_paper = (tab["paper_realisations"].values.astype(float)[:, None]
               if "paper_realisations" in tab else PAPER_REALISATIONS)
    var = np.where(np.isfinite(osd), osd ** 2, 0.0) / r_ours \
        + np.where(np.isfinite(psd), psd ** 2, 0.0) / r_paper
    diff = om - pm
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(var > 0, diff / np.sqrt(var), np.where(diff == 0, 0.0, np.sign(diff) * np.inf))
    z = np.where(np.isfinite(pm) & np.isfinite(om), z, np.nan)
    within = np.where(np.isfinite(psd), np.abs(diff) <= psd, diff == 0) & np.isfinite(pm)
    dims = ("scene", "column")
    out = xr.Dataset(
        {"ours_mean": (dims, om), "ours_sd": (dims, osd), "paper_mean": (dims, pm),
         "paper_sd": (dims, psd), "z": (dims, z), "within": (dims, within),
         "within_count": (("scene",), within.sum(axis=1).astype(int))},
        coords={"scene": tab["scene"].values, "column": cols})
    for key in ("L", "N"):
        out[f"m_delta_{key}_pooled"] = (("scene",), tab[f"m_delta_{key}_pooled"].values)
        out[f"paper_m_delta_{key}_pooled"] = (("scene",), tab[f"paper_m_delta_{key}_pooled"].values)
    if "f_R_slope" in tab:
        out["f_R_slope"] = (("scene", "xy"), tab["f_R_slope"].values)
        out["paper_f_R_slope"] = (("scene", "xy"), tab["paper_f_R_slope"].values)
    out.attrs = {"jaxdig_kind": "paper_comparison", "paper_realisations": PAPER_REALISATIONS,
                 "z": "(ours - paper) / sqrt(sd_ours^2 / R_ours + sd_paper^2 / R_paper)",
                 "within": "|ours - paper| <= the paper's sd (its value, where it has none)"}
    return out


def render_comparison(cmp: xr.Dataset) -> str:
    """:func:`paper_comparison` as a Markdown table: per scene and column,
    ours, the paper's, and z (bold within the paper's error bar), then the
    count of columns within the error bars and the pooled slopes."""
    if not isinstance(cmp, xr.Dataset) or cmp.attrs.get("jaxdig_kind") != "paper_comparison":
        raise JaxdigError("cmp: must be the dataset of analysis.paper_comparison(...)")
    heads = ["scene"] + [h for _, h in COMPARED] + ["within", "pooled m_ΔL, m_ΔN (ours / paper)"]
    forces = "f_R_slope" in cmp
    if forces:
        heads.append("f_R slopes x, y (ours / paper)")
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for i, label in enumerate(cmp["scene"].values):
        cells = [str(label)]
        for j, (col, _) in enumerate(COMPARED):
            digits = 2 if col.startswith(("m_", "delta_L")) else 0 if col == "n_push_total" else 1
            z = float(cmp.z.values[i, j])
            ours = _pm(cmp.ours_mean.values[i, j], cmp.ours_sd.values[i, j], digits)
            paper = _pm(cmp.paper_mean.values[i, j], cmp.paper_sd.values[i, j], digits)
            zt = "-" if not np.isfinite(z) and np.isnan(z) else f"{z:+.1f}"
            zt = f"**{zt}**" if bool(cmp.within.values[i, j]) else zt
            cells.append(f"{ours} / {paper} (z {zt})")
        cells.append(f"{int(cmp.within_count.values[i])} of {len(COMPARED)}")
        pooled = lambda k: (f"{float(cmp[f'm_delta_{k}_pooled'].values[i]):.2f} / "
                            f"{float(cmp[f'paper_m_delta_{k}_pooled'].values[i]):.2f}")
        cells.append(f"{pooled('L')}; {pooled('N')}")
        if forces:
            fo, fp = cmp["f_R_slope"].values[i], cmp["paper_f_R_slope"].values[i]
            paper = lambda v: "-" if not np.isfinite(v) else f"{v:.2f}"
            cells.append(f"{fo[0]:.2f} / {paper(fp[0])}; {fo[1]:.2f} / {paper(fp[1])}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
