"""Where the time of a batched MJX step goes (``capjax bench --plant profile``).

A device trace (``jax.profiler``) of a short batched rollout, with every kernel's time
charged to the part of the MuJoCo pipeline it came from. XLA names each kernel after the
HLO instruction it runs; the compiled module's HLO text gives every instruction's
``op_name`` (the JAX name stack: MJX wraps ``fwd_position``, ``fwd_velocity``,
``fwd_actuation``, ``fwd_acceleration``, ``solve`` and ``euler`` in named scopes) and its
Python stack, from which the table names the MJX function each stage called on the way
(``fwd_position/collision``, ``fwd_position/crb``, ``forward/solve``, ...). So the table
says, e.g., "the constraint solver takes 60 % of the kernel time", and
the busy fraction (union of kernel intervals over the traced wall time) says how much of
the wall the device sat idle between kernels (launch gaps, host syncs of ``while`` loops).

Host-side only: tracing and parsing run outside the jitted core; the rollout itself is
the one :func:`capjax.bench.bench_mjx_bare` times.
"""

from __future__ import annotations

import collections
import glob
import os
import re
import tempfile
import time

import numpy as np

#: Pipeline stages, found in an instruction's op_name (MJX's named scopes), innermost first.
SCOPES = ("solve", "euler", "fwd_acceleration", "fwd_actuation", "fwd_velocity",
          "fwd_position", "sensor")

_INSTR = re.compile(r"^\s*(?:ROOT\s+)?%?([\w.\-]+)\s*=.*?metadata=\{([^}]*)\}")
_FIELD = re.compile(r'(op_name|source_file|stack_frame_id)="?([^"\s]*)"?')
_ROW = re.compile(r"^(\d+) (.*)$")
_KV = re.compile(r"(\w+)=(\d+)")

#: MJX functions whose callees name the part of the pipeline (``fwd_position`` calls
#: ``kinematics``, ``crb``, ``collision``, ``make_constraint``, ...; ``forward`` calls
#: ``solve``). MJX 4.1 moved ``forward``'s body into a private ``_forward`` (which
#: ``rungekutta4`` also calls); a leading underscore is dropped from the label, so kernels
#: of the constraint solver read ``forward/solve`` under either version.
_PIPELINE = {"step", "forward", "_forward", "fwd_position", "fwd_velocity", "fwd_actuation",
             "fwd_acceleration", "euler", "implicit", "rungekutta4"}
_WRAPPERS = {"named_scope.<locals>.wrapper", "wrapper"}
#: Instructions that only hold other kernels (their own trace events would count twice).
_CONTAINERS = ("while", "cond", "call")


def _tables(hlo_text: str):
    """The module's FunctionNames, FileLocations and StackFrames tables (XLA writes the
    Python stack of each instruction there and refers to it by ``stack_frame_id``)."""
    tables, cur = {}, None
    for line in hlo_text.splitlines():
        if line in ("FileNames", "FunctionNames", "FileLocations", "StackFrames"):
            cur = tables.setdefault(line, {})
            continue
        m = _ROW.match(line) if cur is not None else None
        if m is None:
            cur = None if not line.strip() else cur
            continue
        cur[int(m.group(1))] = m.group(2)
    return tables


def _parts(tables) -> dict[int, str]:
    """``{stack frame id: part}``: for an instruction inside the MJX step, the MJX function
    a pipeline stage called on the way to it (``fwd_position/collision``,
    ``forward/solve``, ...); elsewhere the innermost capjax module (``capjax ik.py``),
    else "other"."""
    paths = {k: v.strip('"') for k, v in tables.get("FileNames", {}).items()}
    files = {k: os.path.basename(v) for k, v in paths.items()}
    funcs = {k: v.strip('"') for k, v in tables.get("FunctionNames", {}).items()}
    locs = {k: dict((a, int(b)) for a, b in _KV.findall(v))
            for k, v in tables.get("FileLocations", {}).items()}
    frames = {k: dict((a, int(b)) for a, b in _KV.findall(v))
              for k, v in tables.get("StackFrames", {}).items()}
    out = {}
    for fid in frames:
        chain, f = [], fid
        while f and f in frames and len(chain) < 200:
            loc = locs.get(frames[f].get("file_location_id"), {})
            fn = loc.get("file_name_id")
            chain.append((funcs.get(loc.get("function_name_id"), "?"), files.get(fn, "?"),
                          f"{os.sep}capjax{os.sep}" in paths.get(fn, "")))
            f = frames[f].get("parent_frame_id", 0) - 1  # printed one above the parent's id
        chain = [c for c in reversed(chain) if c[0] not in _WRAPPERS]  # root first
        idx = max((i for i, c in enumerate(chain) if c[0] in _PIPELINE), default=None)
        own = [c for c in chain if c[2]]
        if idx is not None:
            name = chain[idx][0].lstrip("_")
            out[fid] = f"{name}/{chain[idx + 1][0]}" if idx + 1 < len(chain) else name
        elif own:
            out[fid] = f"capjax {own[-1][1]}"
        else:
            out[fid] = "other"
    return out


def hlo_metadata(hlo_text: str) -> dict[str, tuple[str, str]]:
    """``{instruction name: (op_name, part)}`` of a compiled HLO module's text: ``op_name``
    is the JAX name stack, ``part`` the MJX pipeline function it came from (see
    :func:`_parts`; "other" outside the MJX step, "" without stack information). Fusions
    carry their root's metadata, which is where XLA's kernels get their names."""
    parts = _parts(_tables(hlo_text))
    out = {}
    for line in hlo_text.splitlines():
        m = _INSTR.match(line)
        if not m:
            continue
        fields = dict(_FIELD.findall(m.group(2)))
        fid = fields.get("stack_frame_id")
        part = parts.get(int(fid), "") if fid and fid.isdigit() else ""
        out[m.group(1)] = (fields.get("op_name", ""), part)
    return out


def stage_of(op_name: str) -> str:
    """The MJX pipeline stage of an op_name (the innermost of :data:`SCOPES` in it)."""
    parts = set(re.split(r"[/()]", op_name))
    for s in SCOPES:
        if s in parts:
            return s
    return "other"


def _union_ns(intervals) -> float:
    """Length of the union of ``(start, end)`` intervals (ns)."""
    total, end = 0.0, -np.inf
    for s, e in sorted(intervals):
        if s > end:
            total += e - s
            end = e
        elif e > end:
            total += e - end
            end = e
    return total


def kernel_events(xplane_path: str):
    """``[(hlo_op, start_ns, duration_ns)]`` of every executed HLO op in a trace: the
    device planes' kernels on a GPU (memory copies as "memcpy"), the host's thunks where
    there is no device plane (less the ``while``/``cond``/``call`` thunks, which only hold
    other thunks). A kernel without an ``hlo_op`` stat keeps its own name."""
    import jax
    pd = jax.profiler.ProfileData.from_file(xplane_path)
    planes = list(pd.planes)
    dev = [p for p in planes if p.name.startswith("/device:")]
    out = []
    for p in (dev or [p for p in planes if p.name.startswith("/host:")]):
        for line in p.lines:
            if "XLA Modules" in line.name or "Steps" in line.name or "XLA Ops" in line.name:
                continue
            for e in line.events:
                stats = dict(e.stats)
                op = stats.get("hlo_op")
                if dev and op is None:
                    op = "memcpy" if "memcpy" in e.name.lower() else e.name
                if op is None or (not dev and str(op).startswith(_CONTAINERS)):
                    continue
                out.append((str(op), float(e.start_ns), float(e.duration_ns)))
    return out


def _lookup(meta, op):
    """``meta`` entry of a kernel: by instruction name, else by a kernel name that spells
    the instruction's ``.N`` as ``_N``."""
    if op in meta:
        return meta[op]
    alt = re.sub(r"_(\d+)$", r".\1", op)
    return meta.get(alt, ("", "memcpy" if op == "memcpy" else ""))


def profile(fn, args, hlo_text: str, repeats: int = 1):
    """Trace ``repeats`` calls of the compiled ``fn(*args)`` (already warmed up) and charge
    each kernel's time to its stage and MJX function / capjax module (see
    :func:`hlo_metadata`): dict(wall_s, kernel_s, busy_s, n_kernels, by_stage, by_part,
    top) (times in s; ``top``: the 15 costliest instructions as (name, stage, part, s,
    count))."""
    import jax
    meta = hlo_metadata(hlo_text)
    with tempfile.TemporaryDirectory() as tmp:
        jax.profiler.start_trace(tmp)
        t0 = time.perf_counter()
        for _ in range(repeats):
            jax.block_until_ready(fn(*args))
        wall = time.perf_counter() - t0
        jax.profiler.stop_trace()
        files = glob.glob(os.path.join(tmp, "**", "*.xplane.pb"), recursive=True)
        if not files:
            raise RuntimeError("jax.profiler wrote no trace")
        events = kernel_events(max(files, key=os.path.getmtime))
    by_stage, by_part = collections.Counter(), collections.Counter()
    per_op, count = collections.Counter(), collections.Counter()
    for op, _, dur in events:
        op_name, part = _lookup(meta, op)
        by_stage[stage_of(op_name) if op != "memcpy" else "memcpy"] += dur
        by_part[part or "?"] += dur
        per_op[op] += dur
        count[op] += 1
    top = []
    for op, dur in per_op.most_common(15):
        op_name, part = _lookup(meta, op)
        top.append((op, stage_of(op_name), part or "?", dur * 1e-9, count[op]))
    kernel = sum(d for _, _, d in events)
    busy = _union_ns([(s, s + d) for _, s, d in events])
    return dict(wall_s=wall, kernel_s=kernel * 1e-9, busy_s=busy * 1e-9, n_kernels=len(events),
                by_stage={k: v * 1e-9 for k, v in by_stage.most_common()},
                by_part={k: v * 1e-9 for k, v in by_part.most_common()}, top=top)


def profile_mjx_bare(robot_name: str, batch: int, n_steps: int = 20, devices=None,
                     solver=None) -> dict:
    """:func:`profile` of ``batch`` bare MJX worlds stepped ``n_steps`` times (the rollout
    of :func:`capjax.bench.bench_mjx_bare`), plus ``steps_per_s`` of the traced run."""
    import jax
    from capjax import workloads
    with jax.enable_x64(False):
        roll, batched = workloads.bare_rollout(robot_name, batch, n_steps, devices, solver)
        compiled = jax.jit(roll).lower(batched).compile()
        jax.block_until_ready(compiled(batched))
        r = profile(compiled, (batched,), compiled.as_text())
    r["steps_per_s"] = batch * n_steps / r["wall_s"]
    return r


def profile_mjx_closed(robot_name: str, batch: int, duration: float = 0.2, devices=None,
                       solver=None, **config) -> dict:
    """:func:`profile` of the full-body closed loop (controller + IK + MJX: the sweep's
    compiled chunk of :func:`capjax.workloads.closed_loop_runner`; ``config`` overrides
    :class:`capjax.plants.mjx.MjxConfig` fields) for ``batch`` pushed rollouts of
    ``duration`` s, plus ``steps_per_s`` (physics steps) of the traced run."""
    import jax
    from capjax import sweep, workloads
    plant, cfg, runner = workloads.closed_loop_runner(robot_name, batch, duration, devices, solver,
                                                  **config)
    args = workloads.closed_loop_args(plant, runner, batch, duration)
    with sweep._precision(cfg):
        jax.block_until_ready(runner.compiled(*args))
        r = profile(runner.compiled, args, runner.compiled.as_text())
    r["steps_per_s"] = batch * workloads.physics_steps(plant, cfg) / r["wall_s"]
    return r


def format_profile(r: dict, title: str) -> str:
    """A printable table of a :func:`profile` result."""
    k = r["kernel_s"] or float("nan")
    lines = [title,
             f"  wall {r['wall_s'] * 1e3:.1f} ms, kernels {r['kernel_s'] * 1e3:.1f} ms "
             f"({r['n_kernels']} launches), device busy {r['busy_s'] * 1e3:.1f} ms = "
             f"{r['busy_s'] / r['wall_s']:.0%} of the wall"]
    lines.append("  by stage (MJX named scopes):   " + ", ".join(
        f"{s} {v / k:.1%}" for s, v in r["by_stage"].items()))
    lines.append("  by MJX function (stage/callee):")
    small = [v for v in r["by_part"].values() if not v / k >= 0.001]
    for part, v in r["by_part"].items():
        if v / k >= 0.001:
            lines.append(f"    {part:<44} {v * 1e3:>9.2f} ms {v / k:>7.1%}")
    if small:  # (one row for the many tiny ones, so that the rows add up to the kernel time)
        rest = f"({len(small)} parts under 0.1 %)"
        lines.append(f"    {rest:<44} {sum(small) * 1e3:>9.2f} ms {sum(small) / k:>7.1%}")
    lines.append(f"  {'costliest instructions':<36} {'stage':<17} {'MJX function':<34} {'ms':>8} {'calls':>6}")
    for op, st, part, s, c in r["top"]:
        lines.append(f"  {op[:36]:<36} {st:<17} {part[:34]:<34} {s * 1e3:>8.2f} {c:>6}")
    return "\n".join(lines)
