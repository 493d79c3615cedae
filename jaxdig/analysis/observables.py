"""A run's observables (docs/model.md §6): its ejection events, the intervals
between them (Delta L, Delta N_push) and their fits per realisation and
pooled, the resistance-force densities, and the analysis dataset on disk."""

from __future__ import annotations

import os
from numbers import Integral
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from jaxdig import results
from jaxdig.analysis._inputs import check_number, require
from jaxdig.analysis.fits import fit_power_laws, line_fit, log_binned_density, pooled_extreme_fit
from jaxdig.errors import JaxdigError
from jaxdig.scene import SceneError
from jaxdig.status import MovePhase

__all__ = ["ANALYSIS_FORMAT", "REQUIRED", "events", "analyze", "save", "open_dataset", "load"]

#: Version of the analysis dataset layout.
ANALYSIS_FORMAT = 1

#: Variables of a results dataset that :func:`analyze` reads.
REQUIRED = ("n_bumps", "digger_position", "bump_kind", "n_push", "n_ejected",
            "n_push_total", "n_eject_total", "resistance_force", "resistance_abs")


# ==========================================================================
# events
# ==========================================================================

def events(ds: xr.Dataset, *, include_start: bool = False) -> xr.Dataset:
    """The ejection events of every realisation, packed at the front.

    Args:
      ds: a results dataset (:mod:`jaxdig.results` layout).
      include_start: count bump 0 (the initial relaxation) as an event.

    Returns:
      A dataset over ``(realisation, ejection)``: ``event_bump`` (-1 padding),
      ``event_n_push`` (pushes so far, NaN padding), ``event_n_ejected``
      (grains captured, 0 for bump 0, -1 padding), ``event_position``
      (``xy``, NaN padding), and ``n_events`` per realisation.
    """
    require(ds, ("n_bumps", "digger_position", "bump_kind", "n_push", "n_ejected"))
    valid = results.valid_bumps(ds).values
    kind = ds["bump_kind"].transpose("realisation", "bump").values
    is_event = valid & (kind == results.BUMP_EJECTION)
    if include_start:
        is_event[:, 0] |= valid[:, 0]
    n_events = is_event.sum(axis=1)
    size = int(n_events.max(initial=0))
    rank = np.cumsum(is_event, axis=1) - 1
    r, b = np.nonzero(is_event)
    k = rank[r, b]
    n_real = is_event.shape[0]

    bump = np.full((n_real, size), -1, np.int32)
    bump[r, k] = b
    n_push = np.full((n_real, size), np.nan)
    n_push[r, k] = ds["n_push"].transpose("realisation", "bump").values[r, b]
    n_ejected = np.full((n_real, size), -1, np.int32)
    n_ejected[r, k] = ds["n_ejected"].transpose("realisation", "bump").values[r, b]
    if include_start:
        n_ejected[:, 0] = np.where(is_event[:, 0], 0, n_ejected[:, 0])
    position = np.full((n_real, size, 2), np.nan)
    position[r, k] = ds["digger_position"].transpose("realisation", "bump", "xy").values[r, b]

    dims = ("realisation", "ejection")
    return xr.Dataset(
        {"event_bump": (dims, bump, {"units": "1", "long_name": "bump of the ejection event",
                                     "_FillValue": np.int32(-1)}),
         "event_n_push": (dims, n_push, {"units": "1",
                                         "long_name": "pushes made up to the ejection event"}),
         "event_n_ejected": (dims, n_ejected, {"units": "1", "_FillValue": np.int32(-1),
                                               "long_name": "grains captured at the event"}),
         "event_position": ((*dims, "xy"), position,
                            {"units": "d_s", "long_name": "relaxed digger centre after the "
                                                          "ejection event (the trajectory "
                                                          "after each ejection)"}),
         "n_events": (("realisation",), n_events.astype(np.int32),
                      {"units": "1", "long_name": "ejection events"})},
        coords={"realisation": ds["realisation"].values,
                "ejection": np.arange(size, dtype=np.int32), "xy": ["x", "y"]})


# ==========================================================================
# analyze
# ==========================================================================

def _scene_facts(ds: xr.Dataset) -> dict[str, Any]:
    scene = results.scene_of(ds)
    heading = np.array(scene.heading_vector)
    return {"name": scene.name, "diameter": scene.digger.diameter, "heading": heading,
            "periodic": scene.periodic, "scene_json": ds.attrs["scene_json"],
            "push_scale": scene.protocol.alpha_x * scene.protocol.sigma * scene.digger.diameter}


def _intervals(ev: xr.Dataset, heading: np.ndarray):
    """delta_L, delta_L_heading and delta_N_push [R, E-1] from the events."""
    pos = ev["event_position"].values
    n_push = ev["event_n_push"].values
    step = pos[:, 1:] - pos[:, :-1]
    delta_l = np.hypot(step[..., 0], step[..., 1])
    along = step @ heading
    delta_n = n_push[:, 1:] - n_push[:, :-1]
    return delta_l, along, delta_n


def _force_values(ds: xr.Dataset, force: str, until: int | None) -> np.ndarray:
    """f_R along x and y on the push bumps, [R, B, 2], NaN elsewhere."""
    valid = results.valid_bumps(ds).values
    kind = ds["bump_kind"].transpose("realisation", "bump").values
    if force == "abs":
        f = ds["resistance_abs"].transpose("realisation", "bump", "xy").values.astype(float)
    else:
        f = np.abs(ds["resistance_force"].transpose("realisation", "bump", "xy").values
                   .astype(float))
    keep = valid & (kind == results.BUMP_PUSH)
    if "bump_phase" in ds:   # the automated digger's retreats push nothing (§5.3)
        keep &= ds["bump_phase"].transpose("realisation", "bump").values == MovePhase.FORWARD
    if until is not None:
        ejected = np.where(valid, ds["n_ejected"].transpose("realisation", "bump").values, 0)
        before = np.cumsum(ejected, axis=1) - ejected
        keep &= before < until
    return np.where(keep[..., None], f, np.nan)


def _linear_binned(x: np.ndarray, n_bins: int, min_count: int):
    """Densities of values in [0, 1] on ``n_bins`` equal bins, rows [G, n]."""
    ok = np.isfinite(x) & (x >= 0)
    j = np.minimum(np.floor(np.where(ok, x, 0.0) * n_bins), n_bins - 1).astype(np.int64)
    groups = x.shape[0]
    flat = (np.arange(groups)[:, None] * n_bins + j)[ok]
    count = np.bincount(flat, minlength=groups * n_bins).reshape(groups, n_bins)
    n = ok.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        density = count * n_bins / n[:, None]
    centre = (np.arange(n_bins) + 0.5) / n_bins
    return centre, count, np.where(count >= min_count, density, np.nan)


def _row_max(x: np.ndarray) -> np.ndarray:
    """Largest finite value along the last axis; NaN for rows without one."""
    top = np.max(np.where(np.isfinite(x), x, -np.inf), axis=-1, initial=-np.inf)
    return np.where(np.isfinite(top), top, np.nan)


def _normalise_rows(x: np.ndarray) -> np.ndarray:
    """Each row divided by its largest value; negative and missing values
    become NaN, and so does a row whose largest value is 0."""
    top = _row_max(x)[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where((x >= 0) & (top > 0), x / top, np.nan)


def analyze(ds: xr.Dataset, *, bins_per_decade: float = 4.0, min_count: int = 1,
            force_bins: int = 20, force: str = "abs", force_until_ejections: int | None = None,
            include_start: bool = False, n_boot: int = 500, level: float = 0.95,
            seed: int = 0) -> xr.Dataset:
    """Per-realisation statistics of a run, the paper's fits and the MLE fits.

    The statistics are those of the module docstring; every parameter that
    changes them is stored in the result's attributes.

    Args:
      ds: a results dataset (from :func:`jaxdig.run` or :func:`jaxdig.load`).
      bins_per_decade: logarithmic bins per decade of the densities of
        Delta L / Delta L^max and Delta N / Delta N^max (> 0).
      min_count: bins with fewer values are not fitted (>= 1).
      force_bins: equal bins on [0, 1] of f_R / f_R^max (>= 2).
      force: ``"abs"`` (sums of |components| over contacts, the paper's f_R)
        or ``"net"`` (|net force| components).
      force_until_ejections: keep only pushes made before this many grains
        were ejected (None: all pushes).
      include_start: count the initial relaxed position as an event.
      n_boot: bootstrap resamples of the MLE confidence intervals (>= 0).
      level: confidence level of those intervals, in (0, 1).
      seed: seed of the bootstrap.

    Returns:
      A dataset (``jaxdig_kind = "analysis"``) with, per realisation:
      ``n_push_total``, ``n_eject_total``, ``n_events``, ``delta_L_max``,
      ``delta_N_max``, ``slope_delta_L(_se)``, ``slope_delta_N(_se)``,
      ``alpha_delta_L(_se)``, ``alpha_delta_L_ci (bound)``, the
      likelihood-ratio tests ``llr_delta_L_exponential`` /
      ``p_delta_L_exponential`` / ``..._lognormal`` (the same for N),
      ``slope_force(_se) (xy)``; per event ``delta_L``,
      ``delta_L_heading``, ``delta_N_push (realisation, event)``; the
      trajectory ``event_position (realisation, ejection, xy)``; the binned
      densities ``density_delta_L (realisation, bin_L)``,
      ``density_delta_N (realisation, bin_N)``, ``density_force
      (realisation, xy, force_bin)`` and ``density_force_pooled``; and the
      pooled values ``slope_delta_L_pooled`` (the paper's two extreme
      realisations, ``pooled_realisations_L``), ``alpha_delta_L_all`` (MLE on
      all realisations) and ``slope_force_pooled``.

    Raises:
      JaxdigError: a parameter is out of range or the dataset lacks a
        variable; one line that names it.
    """
    check_number("bins_per_decade", bins_per_decade, 0.0, lo_open=True)
    check_number("min_count", min_count, 1, integer=True)
    check_number("force_bins", force_bins, 2, integer=True)
    if force not in ("abs", "net"):
        raise JaxdigError(f"force = {force!r}: must be 'abs' or 'net'")
    if force_until_ejections is not None:
        check_number("force_until_ejections", force_until_ejections, 1, integer=True)
    check_number("n_boot", n_boot, 0, integer=True)
    check_number("level", level, 0.0, 1.0, lo_open=True, hi_open=True)
    check_number("seed", seed, 0, 2 ** 63 - 1, integer=True)
    if not isinstance(ds, xr.Dataset):
        raise JaxdigError(f"ds: must be a jaxdig results dataset (jaxdig.run or jaxdig.load), "
                          f"got {type(ds).__name__}")
    require(ds, REQUIRED)
    facts = _scene_facts(ds)
    realisation = ds["realisation"].values
    n_real = realisation.size

    ev = events(ds, include_start=include_start)
    delta_l, along, delta_n = _intervals(ev, facts["heading"])
    n_int = delta_l.shape[1]

    # the paper's log-binned fits
    norm_l = _normalise_rows(delta_l)
    norm_n = _normalise_rows(delta_n)
    l_max, n_max = _row_max(delta_l), _row_max(delta_n)
    dens_l = log_binned_density(norm_l, bins_per_decade=bins_per_decade, min_count=min_count)
    dens_n = log_binned_density(norm_n, bins_per_decade=bins_per_decade, min_count=min_count)
    fits = {}
    for key, dens in (("L", dens_l), ("N", dens_n)):
        lx = np.broadcast_to(np.log10(dens["centre"]), dens["density"].shape)
        with np.errstate(divide="ignore"):
            ly = np.log10(dens["density"])
        mask = np.isfinite(ly)
        own = line_fit(lx, ly, mask)
        pooled = pooled_extreme_fit(lx, ly, mask, own["slope"])
        fits[key] = (own, pooled)

    # maximum-likelihood fits, per realisation and on all realisations
    mle = {}
    for key, sample, discrete in (("L", delta_l, False), ("N", delta_n, True)):
        own = fit_power_laws(sample, discrete=discrete, n_boot=n_boot, level=level, seed=seed)
        every = fit_power_laws(sample.reshape(1, -1), discrete=discrete, n_boot=n_boot,
                               level=level, seed=seed + 1)
        mle[key] = (own, every)

    # resistance force on log-linear axes
    f = _force_values(ds, force, force_until_ejections)           # [R, B, 2]
    f_norm = _normalise_rows(np.moveaxis(f, 2, 1))                # [R, 2, B]
    centre_f, count_f, dens_f = _linear_binned(f_norm.reshape(n_real * 2, -1), force_bins,
                                               min_count)
    pooled_f = np.moveaxis(f_norm, 1, 0).reshape(2, -1)            # [2, R*B]
    _, count_fp, dens_fp = _linear_binned(pooled_f, force_bins, min_count)
    with np.errstate(divide="ignore"):
        ln_f, ln_fp = np.log(dens_f), np.log(dens_fp)
    cf = np.broadcast_to(centre_f, ln_f.shape)
    own_f = line_fit(cf, ln_f, np.isfinite(ln_f))
    pool_f = line_fit(np.broadcast_to(centre_f, ln_fp.shape), ln_fp, np.isfinite(ln_fp))

    per = ("realisation",)
    per_event = ("realisation", "event")

    def attrs(units, long_name, **extra):
        return {"units": units, "long_name": long_name, **extra}

    data = {
        "n_push_total": (per, ds["n_push_total"].values, attrs("1", "total pushes N_push^tot")),
        "n_eject_total": (per, ds["n_eject_total"].values,
                          attrs("1", "total grains ejected N_eject^tot")),
        "n_events": (per, ev["n_events"].values, attrs("1", "ejection events")),
        "event_bump": ev["event_bump"].variable,
        "event_n_push": ev["event_n_push"].variable,
        "event_position": ev["event_position"].variable,
        "delta_L": (per_event, delta_l, attrs("d_s", "distance between the relaxed digger "
                                                     "positions at consecutive ejection events")),
        "delta_L_heading": (per_event, along, attrs("d_s", "component of that displacement "
                                                           "along the digger's heading")),
        "delta_N_push": (per_event, delta_n, attrs("1", "pushes between consecutive ejection "
                                                        "events", comment="integer values; "
                                                                          "NaN padding")),
        "delta_L_max": (per, l_max, attrs("d_s", "largest Delta L of the realisation")),
        "delta_N_max": (per, n_max, attrs("1", "largest Delta N_push of the realisation")),
        "n_zero_delta_N": (per, (delta_n == 0).sum(axis=1).astype(np.int32),
                           attrs("1", "intervals with no push (left out of the Delta N fits)")),
        "density_delta_L": (("realisation", "bin_L"), dens_l["density"],
                            attrs("1", "density of Delta L / Delta L^max on logarithmic bins")),
        "count_delta_L": (("realisation", "bin_L"), dens_l["count"].astype(np.int32),
                          attrs("1", "values of Delta L / Delta L^max in the bin")),
        "density_delta_N": (("realisation", "bin_N"), dens_n["density"],
                            attrs("1", "density of Delta N / Delta N^max on logarithmic bins")),
        "count_delta_N": (("realisation", "bin_N"), dens_n["count"].astype(np.int32),
                          attrs("1", "values of Delta N / Delta N^max in the bin")),
        "density_force": (("realisation", "xy", "force_bin"),
                          dens_f.reshape(n_real, 2, force_bins),
                          attrs("1", "density of f_R / f_R^max")),
        "count_force": (("realisation", "xy", "force_bin"),
                        count_f.reshape(n_real, 2, force_bins).astype(np.int32),
                        attrs("1", "pushes with f_R / f_R^max in the bin")),
        "density_force_pooled": (("xy", "force_bin"), dens_fp,
                                 attrs("1", "density of f_R / f_R^max, all realisations")),
        "count_force_pooled": (("xy", "force_bin"), count_fp.astype(np.int32),
                               attrs("1", "pushes with f_R / f_R^max in the bin, all "
                                          "realisations")),
        "slope_force": (("realisation", "xy"), own_f["slope"].reshape(n_real, 2),
                        attrs("1", "slope of ln P against f_R / f_R^max")),
        "slope_force_se": (("realisation", "xy"), own_f["se"].reshape(n_real, 2),
                           attrs("1", "standard error of slope_force")),
        "intercept_force": (("realisation", "xy"), own_f["intercept"].reshape(n_real, 2),
                            attrs("1", "intercept of ln P against f_R / f_R^max")),
        "slope_force_pooled": (("xy",), pool_f["slope"],
                               attrs("1", "slope of ln P against f_R / f_R^max, all "
                                          "realisations")),
        "slope_force_pooled_se": (("xy",), pool_f["se"], attrs("1", "its standard error")),
        "intercept_force_pooled": (("xy",), pool_f["intercept"],
                                   attrs("1", "intercept of the pooled force fit")),
    }
    for key, what in (("L", "Delta L / Delta L^max"), ("N", "Delta N / Delta N^max")):
        own, pooled = fits[key]
        data[f"slope_delta_{key}"] = (per, own["slope"], attrs(
            "1", f"slope m of log10 P against log10 of {what} (the paper's fit)"))
        data[f"slope_delta_{key}_se"] = (per, own["se"], attrs("1", "standard error of the slope"))
        data[f"intercept_delta_{key}"] = (per, own["intercept"], attrs("1", "intercept of that "
                                                                           "line (log10 P)"))
        data[f"n_bins_fitted_{key}"] = (per, own["n"].astype(np.int32),
                                        attrs("1", "bins in the slope fit"))
        data[f"slope_delta_{key}_pooled"] = ((), pooled["slope"], attrs(
            "1", "slope of one line through the binned points of the realisations with the "
                 "smallest and largest slopes (Table I, parentheses)"))
        data[f"slope_delta_{key}_pooled_se"] = ((), pooled["se"], attrs("1", "its standard error"))
        data[f"intercept_delta_{key}_pooled"] = ((), pooled["intercept"],
                                                 attrs("1", "intercept of the pooled line"))
        rows = [realisation[r] if r >= 0 else -1 for r in pooled["rows"]]
        data[f"pooled_realisations_{key}"] = (("extreme",), np.array(rows, np.int32), attrs(
            "1", "realisations with the smallest and the largest slope"))
        own_mle, every = mle[key]
        kind = "discrete" if key == "N" else "continuous"
        name = "delta_L" if key == "L" else "delta_N"
        data[f"alpha_{name}"] = (per, own_mle["alpha"], attrs(
            "1", f"MLE exponent of a {kind} power law truncated to the realisation's range"))
        data[f"alpha_{name}_se"] = (per, own_mle["se"], attrs("1", "Fisher standard error"))
        data[f"alpha_{name}_ci"] = (("realisation", "bound"),
                                    np.stack([own_mle["ci_low"], own_mle["ci_high"]], axis=1),
                                    attrs("1", f"percentile bootstrap interval ({level:g})"))
        for alt in ("exponential", "lognormal"):
            data[f"llr_{name}_{alt}"] = (per, own_mle[f"llr_{alt}"], attrs(
                "1", f"log-likelihood ratio power law vs {alt} (> 0 favours the power law)"))
            data[f"p_{name}_{alt}"] = (per, own_mle[f"p_{alt}"],
                                       attrs("1", "Vuong's two-sided p-value"))
        data[f"alpha_{name}_all"] = ((), every["alpha"][0], attrs(
            "1", f"MLE exponent of a {kind} truncated power law, all realisations pooled"))
        data[f"alpha_{name}_all_se"] = ((), every["se"][0], attrs("1", "Fisher standard error"))
        data[f"alpha_{name}_all_ci"] = (("bound",), np.array([every["ci_low"][0],
                                                             every["ci_high"][0]]),
                                        attrs("1", f"percentile bootstrap interval ({level:g})"))
        data[f"x_range_{name}_all"] = (("bound",), np.array([every["x_min"][0],
                                                            every["x_max"][0]]),
                                       attrs("d_s" if key == "L" else "1",
                                             "range the pooled power law is truncated to"))
        for alt in ("exponential", "lognormal"):
            data[f"llr_{name}_all_{alt}"] = ((), every[f"llr_{alt}"][0], attrs(
                "1", f"log-likelihood ratio power law vs {alt}, all realisations"))
            data[f"p_{name}_all_{alt}"] = ((), every[f"p_{alt}"][0],
                                           attrs("1", "Vuong's two-sided p-value"))
    if "status" in ds:
        data["status"] = ds["status"].variable
    if "travel" in ds:
        data["travel"] = (per, ds["travel"].values, attrs("d_s", "final displacement of the "
                                                                 "digger along its heading"))

    coords = {
        "realisation": ("realisation", realisation),
        "event": ("event", np.arange(n_int, dtype=np.int32),
                  {"long_name": "interval between ejection events k and k+1"}),
        "ejection": ("ejection", ev["ejection"].values),
        "xy": ("xy", np.array(["x", "y"])),
        "bound": ("bound", np.array(["low", "high"])),
        "extreme": ("extreme", np.array(["smallest", "largest"])),
        "bin_L": ("bin_L", dens_l["centre"], {"long_name": "geometric bin centre of "
                                                           "Delta L / Delta L^max"}),
        "bin_N": ("bin_N", dens_n["centre"], {"long_name": "geometric bin centre of "
                                                           "Delta N / Delta N^max"}),
        "force_bin": ("force_bin", centre_f, {"long_name": "bin centre of f_R / f_R^max"}),
    }
    out = xr.Dataset(data, coords=coords)
    out.attrs = {
        "jaxdig_kind": "analysis", "jaxdig_format": ANALYSIS_FORMAT,
        "scene_name": facts["name"], "scene_json": facts["scene_json"],
        "digger_diameter": float(facts["diameter"]), "push_scale": float(facts["push_scale"]),
        "bins_per_decade": float(bins_per_decade), "min_count": int(min_count),
        "force_bins": int(force_bins), "force": force,
        "force_until_ejections": -1 if force_until_ejections is None
        else int(force_until_ejections),
        "include_start": int(bool(include_start)), "n_boot": int(n_boot), "level": float(level),
        "seed": int(seed), "realisations": int(n_real),
        "source_title": str(ds.attrs.get("title", "")),
    }
    return out


# ==========================================================================
# files
# ==========================================================================

def save(analysis: xr.Dataset, path: str | os.PathLike) -> Path:
    """Write an analysis dataset to netCDF, atomically (as :func:`jaxdig.results.save`)."""
    return results.save(analysis, path)


def open_dataset(path: str | os.PathLike) -> xr.Dataset:
    """Read a jaxdig results file or analysis file.

    Raises:
      JaxdigError: the file is missing, unreadable, or neither kind; one line
        that names the file.
    """
    path = Path(path)
    ds = results.read_netcdf(path, "file", "netCDF file")
    kind = ds.attrs.get("jaxdig_kind")
    if kind == "results":
        ds = results.check_results(ds, path)
        missing = [n for n in REQUIRED if n not in ds.variables]
        if missing:
            raise JaxdigError(f"{path}: results file lacks {', '.join(missing)}")
        try:
            results.scene_of(ds)
        except (JaxdigError, SceneError) as exc:
            raise JaxdigError(f"{path}: {' '.join(str(exc).split())}") from None
        return ds
    if kind == "analysis":
        fmt = ds.attrs.get("jaxdig_format")
        if not isinstance(fmt, Integral) or not 1 <= fmt <= ANALYSIS_FORMAT:
            raise JaxdigError(f"{path}: analysis format {fmt!r} is not readable by this "
                              f"jaxdig (reads 1 to {ANALYSIS_FORMAT})")
        return ds
    raise JaxdigError(f"{path}: not a jaxdig results or analysis file (jaxdig_kind is "
                      f"{kind!r})")


def load(path: str | os.PathLike) -> xr.Dataset:
    """Read an analysis file written by :func:`save`."""
    ds = open_dataset(path)
    if ds.attrs.get("jaxdig_kind") != "analysis":
        raise JaxdigError(f"{path}: a results file, not an analysis file")
    return ds
