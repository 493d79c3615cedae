"""How many thunks of each compiled loop body XLA's CPU runtime finds ready
at once (issue 4: the thread hand-offs of ``thunk_handoffs.py``, predicted
from the compiled program instead of timed).

XLA's CPU runtime runs a loop body's thunks (fusions, scatters, copies) as a
dataflow graph. A thunk must wait for every earlier thunk (in the body's
schedule) whose buffers it conflicts with: it reads what the other writes,
or writes what the other reads or writes. That includes the loop-carried
buffers, updated in place, and the temporary buffers that buffer assignment
reuses. The executor keeps a FIFO queue of ready thunks; each time it pops
one and more than 8 are still ready (``ThunkExecutor::Execute``, the
session's split threshold of jaxlib 0.10), it hands half of the queue to its
thread pool, a context switch on a loaded core.

This program compiles the engine's one-lane chunk (``map`` strategy) with
XLA's dumps switched on, in a child process (the dump flags must be set
before JAX starts), reads the optimised HLO and its buffer assignment,
rebuilds each while body's (and each conditional branch's) conflict graph,
replays the FIFO executor on it and reports, per body, the thunks, the source thunks, the most thunks ready
after a pop and the pops at which the executor would split. A body with no
such pop runs on the calling thread alone. The phase loops of the relaxer
are the ones that run every step; the outer body runs once per inner loop.

It is a model: it assumes every thunk finishes in the calling thread before
the next pop (true pinned to one core) and counts splits, not the context
switches they cause. Checked against ``thunk_handoffs.py`` on 2026-12-17:
bodies predicted to split measured 0.6-0.7 context switches per step, bodies
predicted not to 0.008-0.012.

Writes ``results/thunk_graph.{json,md}``.

    python benchmarks/thunk_graph.py                  # the default hybrid, ~1 minute
    python benchmarks/thunk_graph.py --method verlet
    python benchmarks/thunk_graph.py --dump DIR       # read an existing dump
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, write_tables  # noqa: E402

SPLIT_THRESHOLD = 8  # Thunk::ExecuteSession::kSplitThreshold in jaxlib 0.10
NOT_THUNKS = {"parameter", "get-tuple-element", "tuple", "constant", "bitcast"}

CHILD = """
import jaxdig
from jaxdig.engine import Engine
scene = jaxdig.preset({scene!r}).replace({{"relax.method": {method!r}, "stop.max_bumps": 1,
                                          "numerics.chunk_steps": 5}})
packings = jaxdig.make_packings(scene, 1, seed=0)
engine = Engine(scene, [0], seed=0, strategy="map", packings=packings)
engine.advance(engine.initial_state())
"""


def dump_engine(scene: str, method: str, out: Path) -> Path:
    """Compile and run one chunk of the engine with XLA's dumps on; the
    optimised ``lane_chunk`` module's path."""
    env = dict(os.environ, XLA_FLAGS=" ".join([
        os.environ.get("XLA_FLAGS", ""), f"--xla_dump_to={out}", "--xla_dump_hlo_as_text",
        "--xla_dump_hlo_module_re=lane_chunk"]).strip())
    # a program loaded from a persistent compilation cache (the test suite's,
    # or one a run left) is not compiled, so XLA would dump nothing
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env["JAXDIG_COMPILE_CACHE"] = "0"
    subprocess.run([sys.executable, "-c", CHILD.format(scene=scene, method=method)],
                   env=env, check=True, stdout=subprocess.DEVNULL)
    return module_file(out)


def module_file(dump: Path) -> Path:
    found = sorted(dump.glob("*lane_chunk.cpu_after_optimizations.txt"))
    if not found:
        raise SystemExit(f"--dump {dump}: no *lane_chunk.cpu_after_optimizations.txt there")
    return found[0]


def buffer_slices(assignment: str) -> dict[str, list[tuple[int, int, int]]]:
    """HLO value name (``name`` or ``name{i}``) -> its (allocation, offset, size)."""
    slices: dict[str, list] = {}
    alloc = None
    for line in assignment.splitlines():
        m = re.match(r"allocation (\d+):", line)
        if m:
            alloc = int(m.group(1))
            continue
        m = re.match(r"\s*value: <\d+ (\S+?)(?: \(phi\))? @\S+> \(size=(\d+),offset=(\d+)\)", line)
        if m and alloc is not None:
            slices.setdefault(m.group(1), []).append((alloc, int(m.group(3)), int(m.group(2))))
    return slices


def computations(hlo: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    name = None
    for line in hlo.splitlines():
        m = re.match(r"^(?:ENTRY )?%(\S+) ", line)
        if m and line.rstrip().endswith("{"):
            name = m.group(1)
            out[name] = []
        elif line.startswith("}"):
            name = None
        elif name is not None:
            out[name].append(line.strip().replace("ROOT ", ""))
    return out


def body_graph(lines: list[str], slices: dict):
    """Thunks of one computation in schedule order, with their conflict edges."""
    insts, order = {}, []
    for line in lines:
        m = re.match(r"%(\S+) = (\(.*?\)|\S+) ([a-z\-]+)\((.*?)\)(.*)$", line)
        if not m:
            continue
        name, shape, op, args, rest = m.groups()
        index = re.search(r"index=(\d+)", rest)
        insts[name] = (op, re.findall(r"%([\w.\-]+)", args), shape,
                       int(index.group(1)) if index else None)
        order.append(name)

    def where(n):
        if n not in insts:
            return slices.get(n, [])
        op, ops, shape, index = insts[n]
        if op == "get-tuple-element":
            src = ops[0]
            if insts.get(src, ("",))[0] == "tuple":
                return where(insts[src][1][index])
            return slices.get(f"{src}{{{index}}}", [])
        if op == "bitcast":
            return where(ops[0])
        if op == "tuple":
            return [s for o in ops for s in where(o)]
        if shape.startswith("("):
            return [s for k in range(256) for s in slices.get(f"{n}{{{k}}}", [])]
        return slices.get(n, [])

    thunks = [n for n in order if insts[n][0] not in NOT_THUNKS]
    uses = {n: ([s for o in insts[n][1] for s in where(o)], where(n)) for n in thunks}

    def overlap(a, b):
        return a[0] == b[0] and a[1] < b[1] + b[2] and b[1] < a[1] + a[2]

    def conflict(u, v):
        (ru, wu), (rv, wv) = uses[u], uses[v]
        return (any(overlap(a, b) for a in wu for b in rv + wv)
                or any(overlap(a, b) for a in ru for b in wv))

    preds = {v: [u for u in thunks[:i] if conflict(u, v)] for i, v in enumerate(thunks)}
    return thunks, preds


def replay(thunks, preds) -> dict:
    """The FIFO executor, one thread: the most thunks still ready after a pop,
    and the pops after which more than the split threshold are."""
    succ = collections.defaultdict(list)
    for v, ps in preds.items():
        for u in ps:
            succ[u].append(v)
    waiting = {v: len(ps) for v, ps in preds.items()}
    queue = collections.deque(v for v in thunks if not preds[v])
    sources, most, splits = len(queue), 0, 0
    while queue:
        n = queue.popleft()
        most = max(most, len(queue))
        splits += len(queue) > SPLIT_THRESHOLD
        for v in succ[n]:
            waiting[v] -= 1
            if waiting[v] == 0:
                queue.append(v)
    return {"thunks": len(thunks), "sources": sources, "most_ready_after_pop": most,
            "splitting_pops": splits}


#: the hybrid's phase loops, by branch of the engine's ``lax.switch`` on the
#: phase (``jaxdig.relax``: PHASE_DAMPED 0, PHASE_FIRE 1, PHASE_CREEP 2)
HYBRID_BRANCHES = {"0": "damped", "1": "FIRE", "2": "creep"}


def role(lines: list[str], method: str) -> str:
    """What a body is, from the op names of its instructions."""
    text = " ".join(lines)
    if "threefry" in text or "jit(_uniform)" in text:
        return "random draw (once a bump)"
    if any(re.search(r" (while|conditional)\(", line) for line in lines):
        # it holds the step loop (or the branch on the phase that does)
        return "outer loop (once an inner loop)"
    # (until 2026-12-17 the engine branched on the phase, a loop per branch;
    # now its phase loops follow each other and read as "step loop")
    branch = sorted(set(re.findall(r"cond/branch_(\d+)_fun/while/body", text)))
    if branch:
        names = [HYBRID_BRANCHES.get(b, b) if method == "hybrid" else b for b in branch]
        return f"step loop, {', '.join(names)} phase"
    if "jit(lane_chunk)/while/body/while/body" in text:
        return "step loop"
    return "other"


def analyse(path: Path, method: str) -> list[dict]:
    hlo = path.read_text()
    slices = buffer_slices(Path(str(path).replace(".txt", "-buffer-assignment.txt")).read_text())
    comps = computations(hlo)
    rows = []
    for body in sorted(set(re.findall(r"body=%([^,}\s]+)", hlo))):
        thunks, preds = body_graph(comps[body], slices)
        rows.append({"body": body, "role": role(comps[body], method), **replay(thunks, preds)})
    # the branches of conditionals run their own executors too (the end of
    # a bump, the list's rebuild, the switch on the phase)
    branches = set()
    for group in re.findall(r"branch_computations=\{([^}]*)\}", hlo):
        branches |= set(re.findall(r"%([^,\s]+)", group))
    for kind in ("true_computation", "false_computation"):
        branches |= set(re.findall(kind + r"=%([^,}\s]+)", hlo))
    for br in sorted(branches):
        thunks, preds = body_graph(comps[br], slices)
        if len(thunks) > SPLIT_THRESHOLD:  # smaller ones can never split
            rows.append({"body": br, "role": "branch of a conditional", **replay(thunks, preds)})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="paper-0.762")
    ap.add_argument("--method", default="hybrid", choices=("hybrid", "verlet", "fire"))
    ap.add_argument("--dump", type=Path, help="analyse this XLA dump folder instead of compiling")
    ap.add_argument("--name", default="thunk_graph")
    args = ap.parse_args(argv)
    if args.dump:
        path = module_file(args.dump)
        rows = analyse(path, args.method)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            rows = analyse(dump_engine(args.scene, args.method, Path(tmp)), args.method)
    for r in rows:
        print(f"{r['role']:34s} {r['thunks']:3d} thunks, {r['sources']:2d} sources, "
              f"at most {r['most_ready_after_pop']:2d} ready after a pop, "
              f"{r['splitting_pops']} splitting pops  ({r['body']})")
    meta = {**machine_info(), "scene": args.scene, "method": args.method,
            "split_threshold": SPLIT_THRESHOLD,
            "command": "python benchmarks/thunk_graph.py " + " ".join(argv or sys.argv[1:])}
    write_tables(args.name, rows, meta)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
