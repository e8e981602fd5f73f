"""Chunked, resumable sweep execution (:func:`run_sweep`)."""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from capjax import _sigint
from capjax.errors import ArgumentError, ConfigError
from capjax.records import record_fields
from capjax.sweep.outdir import (OUT_FORMAT, _atomic_write, _check_space, _chunk_path, _now,
                                 _open_out_dir, _spec_ok, _write_manifest, build_info,
                                 out_dir_lock, study_hash)
from capjax.sweep.runner import (Runner, _compile_times_since, _devices, _report_compile,
                                 choose_chunk, effective_chunk)
from capjax.sweep.size import check_size
from capjax.sweep.spec import SweepSpec

# ---- sweep execution ----------------------------------------------------------------------

class SweepInterrupted(RuntimeError):
    """Raised by :func:`run_sweep` when ``max_chunks`` stopped it before the end."""


def _deferring_interrupts(fn):
    """Run ``fn`` with Ctrl-C acted on only at ``_sigint.check()`` (between chunks)."""
    import functools

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with _sigint.Deferred():
            return fn(*args, **kwargs)
    return wrapped


def run_sweep(spec: SweepSpec, out: str | Path | None = None, *, chunk: int | None = None,
              devices=None, max_chunks: int | None = None,
              on_chunk: Callable[[int, np.ndarray], None] | None = None,
              progress: bool = True, force: bool = False, max_cells: int | None = None):
    """Run every cell of ``spec``'s axes and return the results as an xarray Dataset.

    Args:
        spec: the sweep.
        out: directory for ``spec.toml``, ``sweep.json`` and ``chunks/``; None keeps
            everything in memory (no resume).
        chunk: cells per compiled batch (default 1024 for the LIPM, 32 for MJX, rounded
            up to a multiple of the device count, capped at the cell count). On resume the
            stored size is used.
        devices: number of devices or a list (default all).
        max_chunks: stop after running this many chunks (raises SweepInterrupted).
        on_chunk: called as ``on_chunk(k, cells)`` after chunk ``k`` is on disk.
        progress: show a tqdm bar (cells done, cells/s, time left) on stderr.
        max_cells: run a sweep of more cells than :data:`MAX_CELLS` (10^7 LIPM, 10^5
            MJX) allows unconfirmed; larger ones are refused with an estimate
            (:func:`check_size`) before anything is built.
        force: discard what ``out`` holds of an earlier sweep (spec.toml, sweep.json,
            chunks, results.nc, boundary.nc) and start over.

    Resume: ``out`` is locked against a second writer (:class:`OutDirError`), checked
    for write access and free space before compiling, and its chunks are used only if
    they belong to this study and capjax build (else :class:`OutDirError`: mixing is
    refused); a damaged chunk is named in a :class:`capjax.errors.CapjaxWarning` and run
    again. A Ctrl-C stops after the chunk in flight (KeyboardInterrupt).

    Several hosts (after :func:`capjax.parallel.initialize_distributed`): every process
    calls this with the same spec and ``out``; each chunk is sharded over the devices of
    all hosts; process 0 decides which chunks are finished (its ``out``), writes every file
    and returns the Dataset; the other processes return None.

    The Dataset's attributes hold ``setup_time_s`` (building the MJX plant),
    ``compile_time_s`` and ``run_time_s`` (with ``out``: summed over every session that
    ran its chunks), ``cells_per_s``, ``cells_run`` (this call), ``study`` and the build;
    diverged rollouts are kept (``diverged``) and left out of
    :func:`capjax.results.aggregate`.
    """
    if max_chunks is not None and int(max_chunks) < 0:
        raise ConfigError(f"max_chunks = {max_chunks} must be >= 0 (--max-chunks N)")
    if not isinstance(spec, SweepSpec):
        raise ArgumentError(f"run_sweep(spec=...) takes a SweepSpec, got {type(spec).__name__} "
                            f"{spec!r}: load it first with capjax.load_spec(...)")
    if not spec.axes:
        raise ConfigError(f"spec {spec.name!r} has no [axes]: nothing to sweep")
    # (before the out directory is made or locked: a refused sweep leaves nothing behind)
    check_size(spec, spec.grid(), f"sweep {spec.name!r}", max_cells=max_cells, devices=devices,
               progress=progress and _is_writer())
    writer_out = out is not None and _is_writer()
    lock = out_dir_lock(out) if writer_out else contextlib.nullcontext()
    with lock, _sigint.Deferred():
        return _run_sweep(spec, out, chunk, devices, max_chunks, on_chunk, progress, force)


def _is_writer() -> bool:
    from capjax import parallel
    return parallel.is_writer()


def _run_sweep(spec, out, chunk, devices, max_chunks, on_chunk, progress, force):
    t_call = time.perf_counter()
    from tqdm.auto import tqdm

    from capjax import parallel, results
    from capjax.parallel import round_up
    grid = spec.grid()
    devs = _devices(devices)
    n = grid.n_cells
    fields = tuple(record_fields(spec.plant))
    out = None if out is None else Path(out)
    notes = []
    writer = parallel.is_writer()  # multi-host: process 0 owns the files (see module doc)
    progress = progress and writer

    def auto():
        c, note = choose_chunk(spec.config, n, devs, errors=spec.has_errors)
        notes.append(note)
        return c

    loaded, manifest = {}, None
    if out is not None and writer:
        chunk, loaded, manifest = _open_out_dir(out, spec, chunk, len(devs), n, fields, auto,
                                                force)
    elif out is None:
        chunk = auto() if chunk is None else effective_chunk(n, chunk, len(devs), spec.plant)
    chunk = int(parallel.broadcast(np.asarray(chunk if writer else 0, np.int64)))
    if progress and notes:
        print(notes[0], flush=True)
    n_chunks = -(-n // chunk)
    store: dict[str, np.ndarray] = {}
    done = np.zeros(n, bool)
    chunk_times: dict[int, float] = {}

    def put(cells, rec):
        for k, v in rec.items():
            if k not in store:
                store[k] = np.zeros(n, v.dtype)
            store[k][cells] = v
        done[cells] = True  # (cells of disjoint chunks: checked against the layout on load)

    finished = np.zeros(n_chunks, bool)
    for k, (cells, rec, meta) in loaded.items():
        put(cells, rec)
        finished[k] = True
        chunk_times[k] = float(meta.get("run_time_s", float("nan")))
    finished = np.asarray(parallel.broadcast(finished), bool)
    todo = [k for k in range(n_chunks) if not finished[k]]
    if not writer:  # the other hosts run the same chunks but hold no finished ones
        for k in np.nonzero(finished)[0]:
            done[k * chunk:min((k + 1) * chunk, n)] = True
    if out is not None and writer and todo:
        todo_cells = sum(min((k + 1) * chunk, n) - k * chunk for k in todo)
        _check_space(out, todo_cells, n, len(fields))

    # (the compile lines print with or without the progress bar: minutes of silence
    # otherwise)
    runner = (Runner(spec.config, round_up(chunk, len(devs)), devs, announce=writer,
                     errors=spec.has_errors, push_layout=grid.push_layout)
              if todo else None)
    t_setup, t_compile = _compile_times_since(t_call)
    _sigint.check()  # a Ctrl-C during the compilation
    if runner and writer:
        _report_compile(runner, spec, t_setup, t_compile)
    if out is not None and writer:
        # written once the chunk size is accepted (compiled), so a refused --chunk leaves
        # nothing behind; chunks written before it are found by their files alone
        if not _spec_ok(out, spec):
            _atomic_write(out / "spec.toml", lambda f: f.write(spec.to_toml()), "w")
        session = (dict(started=_now(), compile_time_s=float(t_compile),
                        setup_time_s=float(t_setup), devices=len(devs)) if todo else None)
        if session or manifest is None or manifest.get("chunk") != chunk:
            manifest = _write_manifest(out, spec, chunk, n, manifest, session)
    t_run0 = last = time.perf_counter()
    ran = 0
    bar = tqdm(total=n, initial=int(done.sum()), unit="cell", desc=spec.name,
               disable=not progress or not todo, dynamic_ncols=True, smoothing=0.1)
    study, build = study_hash(spec), build_info(spec.plant)

    def finish(k, cells, handle):
        nonlocal ran, last
        rec = runner.fetch(handle)
        now = time.perf_counter()
        chunk_times[k] = now - last
        last = now
        if out is not None and writer:
            meta = dict(format=OUT_FORMAT, study=study, build=build, chunk=int(k),
                        chunk_size=int(chunk), n_cells=int(n), run_time_s=chunk_times[k])
            _atomic_write(_chunk_path(out, k), lambda f: np.savez(
                f, cells=cells, meta=np.array(json.dumps(meta)), **rec))
        put(cells, rec)
        ran += 1
        bar.update(len(cells))
        if on_chunk is not None:
            on_chunk(k, cells)

    try:
        pending = None
        for i, k in enumerate(todo):
            if max_chunks is not None and i >= max_chunks:
                break
            _sigint.check()
            cells = np.arange(k * chunk, min((k + 1) * chunk, n))
            params, pushes = grid.inputs(cells)
            handle = runner.dispatch(params, spec.gait, pushes,
                                     grid.errors(cells) if spec.has_errors else None)
            if pending is not None:
                finish(*pending)
            pending = (k, cells, handle)
        if pending is not None:
            finish(*pending)
    finally:
        bar.close()
    _sigint.check()
    t_run = time.perf_counter() - t_run0
    if not done.all():
        raise SweepInterrupted(f"stopped after {ran} chunk(s): {int(done.sum())}/{n} cells "
                               f"done; run again with the same spec and out dir to resume")
    if not writer:
        return None
    cells_run = min(ran * chunk, n)
    timing = dict(compile_time_s=float(t_compile), setup_time_s=float(t_setup),
                  run_time_s=float(t_run), cells=int(n), cells_run=int(cells_run),
                  cells_per_s=float(cells_run / t_run) if ran and t_run > 0 else float("nan"),
                  chunk=int(chunk), n_devices=len(devs),
                  wall_time_s=time.perf_counter() - t_call)
    if out is not None:
        # the study's own times, whatever sessions ran it: a rerun of a finished sweep does
        # not report zeros; a chunk from before times were recorded (NaN) makes them NaN
        sessions = manifest.get("sessions", []) if manifest else []
        total = float(sum(chunk_times.values()))
        timing.update(compile_time_s=float(sum(s.get("compile_time_s", 0.0) for s in sessions)),
                      setup_time_s=float(sum(s.get("setup_time_s", 0.0) for s in sessions)),
                      run_time_s=total, sessions=len(sessions),
                      cells_per_s=float(n / total) if total > 0 else float("nan"))
    ds = results.build_dataset(spec, grid, {k: v.reshape(grid.shape) for k, v in store.items()},
                               timing, devices=devs)
    if out is not None and manifest:
        ds.attrs["started"] = manifest.get("created", ds.attrs["created"])
    return ds
