"""Out directories of resumable sweeps: the lock, the manifest (``sweep.json``), chunk
files, build identity and atomic writes."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capjax.build import build_info, study_hash
from capjax.errors import OutDirError
from capjax.sweep.runner import effective_chunk
from capjax.sweep.spec import SweepSpec, _canon

# ---- out directories ----------------------------------------------------------------------
#
# An out dir holds one study run by one capjax build. ``sweep.json`` (the manifest) and every
# chunk file carry the study hash (of the canonical spec) and the build (capjax version, a
# hash of the package's sources, JAX versions; the git revision is recorded, not compared):
# a resume refuses chunks of another study or build instead of mixing them (``force``
# discards them). The chunks are the record: a missing, unreadable or edited manifest is
# rebuilt from them, and a damaged chunk is named and run again. One process writes at a
# time (``<out>/.lock``).

#: Layout version of ``sweep.json`` and of the chunk files' ``meta`` entry.
OUT_FORMAT = 2
#: Files of an out dir that ``force`` discards (nothing else in it is touched).
_OWNED_FILES = ("spec.toml", "sweep.json", "results.nc", "boundary.nc")
#: Room kept free beyond the chunks and results.nc (the figures: a few MB).
SPACE_MARGIN = 16 * 2**20
_LOCKS: dict[str, Any] = {}


def _warn(msg: str) -> None:
    import warnings

    from capjax.errors import CapjaxWarning
    warnings.warn(msg, CapjaxWarning, stacklevel=3)


def _build_diff(old: Mapping, new: Mapping) -> list[str]:
    """What differs between two builds, as 'key old -> new' (the revision is informative:
    a commit that changes no package source is the same build)."""
    return [f"{k} {old.get(k, 'unknown')} -> {new.get(k, 'unknown')}"
            for k in sorted(set(old) | set(new)) if k != "revision" and old.get(k) != new.get(k)]


def _revisions(old: Mapping, new: Mapping) -> str:
    return f"revision {old.get('revision', 'unknown')}, this one {new.get('revision', 'unknown')}"


def _prepare_dir(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise OutDirError(f"the out directory {out} is an existing file: pass a directory "
                          f"(--out DIR)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutDirError(f"cannot create the out directory {out}: {e.strerror or e}") from e


@contextlib.contextmanager
def out_dir_lock(out: str | Path):
    """Hold ``<out>/.lock`` while writing into ``out`` (re-entrant in one process). Another
    process holding it is an :class:`OutDirError`; the OS releases it when its holder
    dies, even by SIGKILL, so a killed sweep never leaves the directory locked."""
    from filelock import FileLock, Timeout
    out = Path(out)
    _prepare_dir(out)
    key = str(out.resolve())
    lock = _LOCKS.get(key)
    if lock is None:
        lock = _LOCKS[key] = FileLock(str(out / ".lock"), timeout=0)
    owner = out / ".lock.owner"
    try:
        lock.acquire(timeout=0)
    except Timeout:
        try:
            who = f" ({owner.read_text().strip()})"
        except OSError:
            who = ""
        raise OutDirError(f"{out} is in use: another capjax process{who} is writing into it; "
                          f"wait for it to finish, or pass another --out") from None
    except OSError as e:
        raise OutDirError(f"cannot write into the out directory {out}: {e.strerror or e}") from e
    try:
        if lock.lock_counter == 1:
            import socket
            try:
                owner.write_text(f"pid {os.getpid()} on {socket.gethostname()}\n")
            except OSError:
                pass  # the lock itself holds; the note only helps the message
        yield
    finally:
        lock.release()


def _check_writable(d: Path) -> None:
    probe = d / f".write-probe-{os.getpid()}"
    try:
        with open(probe, "wb") as f:
            f.write(b"capjax")
        probe.unlink()
    except OSError as e:
        raise OutDirError(f"cannot write into {d}: {e.strerror or e} (checked before "
                          f"compiling; pass a writable --out)") from e


def _check_space(out: Path, todo_cells: int, n_cells: int, n_fields: int) -> None:
    """Enough free space for the chunks still to run, results.nc and the figures (8 bytes a
    field a cell: the records are at most 8-byte values)."""
    need = 8 * (n_fields + 1) * todo_cells + 8 * (n_fields + 4) * n_cells + SPACE_MARGIN
    free = shutil.disk_usage(out).free
    if free < need:
        raise OutDirError(f"{out} has {free / 2**20:.1f} MiB free; this sweep needs about "
                          f"{need / 2**20:.1f} MiB (chunks, results.nc, figures): free some "
                          f"space or pass another --out")


def _discard(out: Path) -> int:
    """``force``: remove what a sweep wrote into ``out``; returns the chunks removed."""
    n = 0
    for f in _OWNED_FILES:
        (out / f).unlink(missing_ok=True)
    chunks = out / "chunks"
    if chunks.is_dir():
        for p in chunks.iterdir():
            if p.name.startswith("chunk_") and (p.suffix == ".npz" or ".tmp-" in p.name):
                n += p.suffix == ".npz"
                p.unlink()
    return n


class _Damaged(Exception):
    """A chunk file that cannot be used as it is (the reason): it is run again."""


def _read_chunk(path: Path, fields: Sequence[str]) -> tuple[dict | None, np.ndarray, dict]:
    """(meta, cells, record) of a chunk file (meta None: written by capjax before the
    format carried one). Anything unreadable is :class:`_Damaged`."""
    import zipfile
    try:
        size = path.stat().st_size
        if size == 0:
            raise _Damaged("empty file")
        if not zipfile.is_zipfile(path):
            raise _Damaged(f"not an npz archive ({size} bytes; truncated or overwritten)")
        with np.load(path, allow_pickle=False) as z:
            names = set(z.files)
            missing = [f for f in ("cells", *fields) if f not in names]
            if missing:
                raise _Damaged(f"no field {missing[0]!r}")
            meta = json.loads(str(z["meta"][()])) if "meta" in names else None
            cells = np.asarray(z["cells"])
            rec = {f: np.asarray(z[f]) for f in fields}
    except _Damaged:
        raise
    except Exception as e:  # noqa: BLE001 - BadZipFile, EOFError, ValueError, zlib.error...
        raise _Damaged(f"{type(e).__name__}: {e}" if str(e) else type(e).__name__) from None
    if meta is not None and not (isinstance(meta, dict) and isinstance(meta.get("build"), dict)
                                 and all(k in meta for k in ("study", "chunk", "chunk_size",
                                                             "n_cells"))):
        raise _Damaged("its meta entry lacks study, build or layout")
    return meta, cells, rec


def _chunk_index(p: Path) -> int | None:
    m = re.fullmatch(r"chunk_(\d+)\.npz", p.name)
    return int(m.group(1)) if m else None


def _open_out_dir(out: Path, spec: SweepSpec, chunk: int | None, n_dev: int, n_cells: int,
                  fields: Sequence[str], auto: Callable[[], int] | None = None,
                  force: bool = False):
    """Open ``out`` for ``spec`` (the lock held): check it, load its finished chunks.

    Returns ``(chunk, loaded, manifest)``: the chunk size (the stored one when chunks
    exist; else ``chunk``, or ``auto()``), ``{k: (cells, record, meta)}`` of the valid
    chunks, and the stored manifest (None if absent or unreadable)."""
    study, build = study_hash(spec), build_info(spec.plant)
    if force:
        n = _discard(out)
        if n:
            _warn(f"--force: discarded {n} chunk(s) of the previous sweep in {out}")
    chunks_dir = out / "chunks"
    try:
        chunks_dir.mkdir(exist_ok=True)
    except OSError as e:
        raise OutDirError(f"cannot create {chunks_dir}: {e.strerror or e}") from e
    _check_writable(out)
    _check_writable(chunks_dir)
    for d in (out, chunks_dir):  # left by a killed writer (we hold the lock)
        for t in d.glob("*.tmp-*"):
            t.unlink(missing_ok=True)
    again = "resume with the same spec, pass another --out, or --force to start over"

    spec_path, manifest_path = out / "spec.toml", out / "sweep.json"
    if spec_path.exists():
        try:
            old = tomllib.loads(spec_path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            old = None
            _warn(f"{spec_path} is unreadable ({e}): written again from the spec")
        if old is not None and _canon(old) != _canon(spec.raw):
            diff = sorted(k for k in set(old) | set(spec.raw)
                          if _canon(old.get(k)) != _canon(spec.raw.get(k)))
            raise OutDirError(f"{out} holds a different sweep (spec.toml differs in {diff}): "
                              f"{again} (or delete {out})")

    manifest, unreadable = None, False
    if manifest_path.exists():
        try:
            manifest = json.loads(manifest_path.read_text())
            if not isinstance(manifest, dict):
                raise ValueError("not a JSON object")
            if manifest.get("format") == OUT_FORMAT:
                for k, t in (("study", str), ("build", dict), ("chunk", int),
                             ("n_cells", int)):
                    if not isinstance(manifest.get(k), t):
                        raise ValueError(f"no valid {k!r} entry")
        except (ValueError, UnicodeDecodeError) as e:
            _warn(f"{manifest_path} is unreadable ({e}): rebuilt from the chunks")
            manifest, unreadable = None, True
        if manifest is not None and manifest.get("format") != OUT_FORMAT:
            manifest = None  # an older capjax's: its chunks, if any, are refused below
        if manifest is not None and manifest["study"] != study:
            raise OutDirError(f"{out} holds another study (sweep.json: study "
                              f"{manifest['study']}, this spec {study}"
                              f"{'; its spec.toml is gone' if not spec_path.exists() else ''}"
                              f"): {again}")

    n_chunks_max = None
    found: list[tuple[int, Path, dict, np.ndarray, dict]] = []
    foreign: list[str] = []
    for p in sorted(chunks_dir.glob("chunk_*.npz")):
        k = _chunk_index(p)
        if k is None:
            continue
        try:
            meta, cells, rec = _read_chunk(p, fields)
        except _Damaged as e:
            _warn(f"{p} is damaged ({e}): running chunk {k} again")
            continue
        if meta is None:
            foreign.append(f"{p.name} (written by an older capjax, without a study hash)")
        elif meta["study"] != study:
            foreign.append(f"{p.name} (study {meta['study']}, this spec {study})")
        elif _build_diff(meta["build"], build):
            foreign.append(f"{p.name} (another capjax build: "
                           f"{'; '.join(_build_diff(meta['build'], build))}; "
                           f"{_revisions(meta['build'], build)})")
        else:
            found.append((k, p, meta, cells, rec))
    if foreign:
        more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
        raise OutDirError(f"{out} holds chunks this sweep must not mix with its own: "
                          f"{', '.join(foreign[:3])}{more}. Pass another --out, resume with "
                          f"the study and capjax build that wrote them, or --force to "
                          f"discard them and start over")
    if found and manifest is not None and _build_diff(manifest["build"], build):
        raise OutDirError(f"{out} was started by another capjax build "
                          f"({'; '.join(_build_diff(manifest['build'], build))}; "
                          f"{_revisions(manifest['build'], build)}): {again}")

    stored = None
    if found:
        sizes = [int(m["chunk_size"]) for _, _, m, _, _ in found]
        stored = max(set(sizes), key=sizes.count)
        if manifest is None and not unreadable:
            _warn(f"{manifest_path} is missing: rebuilt from the {len(found)} chunk(s) "
                  f"(chunk size {stored})")
        elif manifest is not None and manifest["chunk"] != stored:
            _warn(f"{manifest_path} gives chunk size {manifest['chunk']} but its chunks were "
                  f"run with {stored}: using {stored} (sweep.json rewritten)")
        if chunk is not None and effective_chunk(n_cells, chunk, n_dev, spec.plant) != stored:
            raise OutDirError(f"{out} was started with chunk size {stored}: resume with "
                              f"--chunk {stored} (or omit --chunk), use another --out, or "
                              f"--force to start over")
        c = stored
    elif auto is not None and chunk is None:
        c = auto()
    else:
        c = effective_chunk(n_cells, chunk, n_dev, spec.plant)
    n_chunks_max = -(-n_cells // c)
    loaded = {}
    for k, p, meta, cells, rec in found:
        want = np.arange(k * c, min((k + 1) * c, n_cells))
        if k >= n_chunks_max or int(meta["chunk"]) != k or int(meta["chunk_size"]) != c \
                or int(meta["n_cells"]) != n_cells:
            why = (f"it is chunk {meta['chunk']} of {meta['chunk_size']} cells, here chunk "
                   f"{k} of {c} (of {n_cells} cells) belongs")
        elif not (cells.shape == want.shape and np.array_equal(cells, want)):
            why = "its cells are not the chunk's"
        elif any(v.shape != want.shape for v in rec.values()):
            why = "a field has the wrong length"
        else:
            loaded[k] = (cells, rec, meta)
            continue
        if k >= n_chunks_max:
            _warn(f"{p} is not a chunk of this sweep ({why}): ignored")
        else:
            _warn(f"{p} is damaged ({why}): running chunk {k} again")
    return c, loaded, manifest


def _write_manifest(out: Path, spec: SweepSpec, chunk: int, n_cells: int,
                    manifest: dict | None, session: dict | None = None) -> dict:
    keep = manifest if manifest is not None and manifest.get("study") == study_hash(spec) \
        else {}
    info = {"format": OUT_FORMAT, "study": study_hash(spec), "name": spec.name,
            "build": build_info(spec.plant), "chunk": int(chunk), "n_cells": int(n_cells),
            "created": keep.get("created") or _now(),
            "sessions": list(keep.get("sessions", [])) + ([session] if session else [])}
    _atomic_write(out / "sweep.json", lambda f: f.write(json.dumps(info, indent=1)), "w")
    return info


def _now() -> str:
    import datetime
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _atomic_write(path: Path, write: Callable[[Any], None], mode="wb") -> None:
    """Write to a temp file beside ``path`` and rename it over ``path``: a killed process
    leaves either the old file or the complete new one (no fsync: process kills, not
    power loss, are what resume guards against). A failed write (disk full) removes the
    temp file and is an :class:`OutDirError` naming ``path``."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, mode) as f:
            write(f)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise OutDirError(f"cannot write {path}: {e.strerror or e}; the finished chunks are "
                          f"kept: free space (or make it writable) and run again") from e



def _chunk_path(out: Path, k: int) -> Path:
    return out / "chunks" / f"chunk_{k:05d}.npz"




def _spec_ok(out: Path, spec: SweepSpec) -> bool:
    """Whether ``out/spec.toml`` holds ``spec`` (readable and equal)."""
    try:
        return _canon(tomllib.loads((out / "spec.toml").read_text())) == _canon(spec.raw)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
