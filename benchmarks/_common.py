"""Shared helpers of the benchmark programs: machine description and the
JSON + Markdown tables they write under ``benchmarks/results/``."""

from __future__ import annotations

import json
import os
import platform
import time
from importlib.metadata import version
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def cpu_model() -> str:
    """The CPU's model name and whether it has AVX-512 (Linux; "n/a"
    elsewhere): XLA compiles for the host's instruction set, so the
    rounding, and with it a chaotic run's realisations, can differ from
    one CPU to another."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return "n/a"
    first = {}  # each key's first value (the first core's)
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if sep:
            first.setdefault(key.strip(), value.strip())
    avx512 = "avx512f" in first.get("flags", "").split()
    return first.get("model name", "n/a") + (", AVX-512" if avx512 else "")


def machine_info() -> dict:
    def v(name):
        try:
            return version(name)
        except Exception:
            return "n/a"
    import jax
    return {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "machine": platform.machine(), "processor": platform.processor() or platform.machine(),
        "cpu": cpu_model(),
        "cpus": os.cpu_count(), "python": platform.python_version(),
        "backend": jax.default_backend(), "devices": len(jax.devices()),
        "jax": v("jax"), "jax-md": v("jax-md"), "jaxdig": v("jaxdig"),
        "XLA_FLAGS": os.environ.get("XLA_FLAGS", ""),
    }


def timed_engine(engine, first: int):
    """Run ``engine`` (``jaxdig._engine.driver.Engine``) to its end, chunk
    by chunk, and time it from the first chunk after which every lane has
    passed bump ``first`` (the compile and the first bumps left out):
    ``(wall, bumps, pushes, steps, before, record)``, the counts summed
    over the lanes from that chunk on, ``before`` the time up to it."""
    state = engine.initial_state()
    t0 = time.perf_counter()
    mark = t_mark = None
    while engine.running(state):
        state = engine.advance(state)
        counts = engine.counts(state)
        if mark is None and counts[:, 1].min() >= first:
            mark, t_mark = counts.sum(axis=0), time.perf_counter()
    wall = time.perf_counter() - t_mark
    bumps, pushes, steps = (float(c) for c in (engine.counts(state).sum(axis=0) - mark)[1:4])
    return wall, bumps, pushes, steps, t_mark - t0, engine.record(state)


def write_tables(name: str, rows: list[dict], meta: dict) -> None:
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    cols = list(dict.fromkeys(k for r in rows for k in r))
    fmt = lambda x: f"{x:.4g}" if isinstance(x, float) else str(x)
    lines = [f"# {name}", ""] + [f"- {k}: {fmt(v)}" for k, v in meta.items()] + [""]
    lines += ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    (RESULTS / f"{name}.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {RESULTS / name}.json and .md")


def parse_sets(items) -> dict:
    """``--set`` options, ``["contact.mu=0.16666666666666666", ...]``, as
    scene changes (TOML values: numbers, true/false, quoted strings; a bare
    word is taken as a string)."""
    import tomllib

    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep:
            raise SystemExit(f"--set {item!r}: must be FIELD=VALUE")
        try:
            out[key] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = text
    return out
