# SPDX-License-Identifier: BSD-3-Clause
"""Batch conversion: every series under a folder to renderings, slices and reports.

:func:`run_batch` scans ``root`` with :func:`shearcast.io.dicom.scan` (the discovery
``shearcast info`` uses) and, per series, writes into ``out_dir/<key>/``:

* ``info.json`` -- the ``shearcast info --json`` document of that series (with its value range);
* ``renders/<view>.<format>`` -- the recipe's renderings (:mod:`shearcast.recipe`);
* ``slices/<plane>_<index>.<format>`` -- the slice export, when asked
  (:func:`shearcast.slices.export_slices`);
* ``thumb.png`` -- a small picture for the gallery;
* ``.done.json`` -- the done-marker, written last: status, outputs, error, timing and a hash
  of the configuration.

plus ``out_dir/index.csv`` and ``out_dir/index.html`` (a static gallery of thumbnails) for the
whole run. ``<key>`` is the series' selector UID with characters other than letters, digits,
``.``, ``_`` and ``-`` replaced by ``_`` (``1.2.3#2`` -> ``1.2.3_2``).

Robustness
    A series that fails (unreadable pixels, bad geometry, ...) is recorded with its error and
    the batch goes on. Every file is written atomically (temporary file beside it, then
    ``os.replace``), so a killed run leaves no half-written output; leftover temporary files
    are removed by the next run. A series whose marker matches the configuration is skipped,
    so re-running does only what is missing (``retry_failed=True`` redoes recorded failures).
    Ctrl-C cancels pending work, stops the workers and re-raises ``KeyboardInterrupt``.

Execution
    ``workers=N`` (default: the CPU count) runs series on a local
    :class:`concurrent.futures.ProcessPoolExecutor` (``spawn`` start method); ``workers=0``
    runs them in this process, one after the other. ``scheduler=ADDRESS`` sends them to a
    Dask distributed cluster instead (``distributed.Client(ADDRESS)``; the optional extra
    ``shearcast[batch]``); the workers must see ``root`` and ``out_dir`` at the same paths
    (see ``docs/batch.md``).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import dataclasses
import hashlib
import html
import io
import json
import multiprocessing
import os
import re
import signal
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from shearcast._atomic import TEMP_MARKER, atomic_path, write_text_atomic
from shearcast._version import __version__
from shearcast.errors import ParameterError, ShearcastError
from shearcast.recipe import Recipe, run_recipe

__all__ = [
    "INDEX_COLUMNS",
    "MARKER_NAME",
    "BatchResult",
    "DependencyError",
    "SeriesResult",
    "SeriesTask",
    "process_series",
    "run_batch",
    "series_key",
]

#: File name of the per-series done-marker.
MARKER_NAME = ".done.json"
#: Columns of ``index.csv``, in order.
INDEX_COLUMNS = (
    "key", "status", "this_run", "uid", "modality", "description", "n_images", "shape",
    "source", "info", "thumbnail", "renders", "slices", "error", "seconds",
)  # fmt: skip
#: Version of the marker layout; a different version means "not done".
_MARKER_VERSION = 1
#: Version of the ``info.json`` layout (the same as ``shearcast info --json``).
_INFO_SCHEMA_VERSION = 1
_THUMB_SIDE = 160
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


class DependencyError(ShearcastError, ImportError):
    """An optional dependency (here: dask.distributed, the ``batch`` extra) is missing."""


def series_key(uid: str) -> str:
    """The output folder name of a series: its UID with unsafe characters replaced."""
    return _UNSAFE.sub("_", uid) or "series"


# -- one series -------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SeriesTask:
    """Everything a worker needs to convert one series (plain, picklable data).

    Attributes
    ----------
    key : str
        Output folder name under the batch's output folder.
    uid : str
        The series' selector UID (:attr:`shearcast.io.dicom.SeriesInfo.uid`).
    files : tuple of str
        Its files (absolute paths, as the workers see them).
    out_dir : str
        ``<batch output>/<key>``.
    recipe_json : str or None
        The recipe to render, as JSON; None renders nothing.
    slices : mapping or None
        Keyword arguments of :func:`shearcast.slices.export_slices`; None exports no slices.
    config_hash : str
        Hash of the configuration, stored in the marker.
    threads : int or None
        Threads for loading and rendering.
    source : str
        The series' folder relative to the batch root (for the index).
    """

    key: str
    uid: str
    files: tuple[str, ...]
    out_dir: str
    recipe_json: str | None
    slices: Mapping[str, Any] | None
    config_hash: str
    threads: int | None = None
    source: str = ""


@dataclasses.dataclass(frozen=True)
class SeriesResult:
    """What became of one series (the marker's content, and one row of the index)."""

    key: str
    uid: str
    status: str  # "ok" or "error"
    modality: str = ""
    description: str = ""
    n_images: int = 0
    shape: tuple[int, ...] = ()
    source: str = ""
    outputs: tuple[str, ...] = ()  # relative to the series folder
    thumbnail: str = ""
    error: str = ""
    seconds: float = 0.0
    config_hash: str = ""
    this_run: str = "done"  # "done", "skipped" or "failed"

    def to_marker(self) -> dict[str, Any]:
        """The marker document."""
        doc = dataclasses.asdict(self)
        doc.pop("this_run")
        doc["marker_version"] = _MARKER_VERSION
        doc["shape"] = list(self.shape)
        doc["outputs"] = list(self.outputs)
        return doc

    @classmethod
    def from_marker(cls, doc: Mapping[str, Any]) -> SeriesResult:
        """Read a marker document back (as a skipped series)."""
        fields = {f.name for f in dataclasses.fields(cls)}
        kwargs = {k: v for k, v in doc.items() if k in fields}
        kwargs["shape"] = tuple(kwargs.get("shape", ()))
        kwargs["outputs"] = tuple(kwargs.get("outputs", ()))
        kwargs["this_run"] = "skipped"
        return cls(**kwargs)


def _info_document(result: Any, info: Any, volume: Any) -> dict[str, Any]:
    """The ``shearcast info --json --series UID`` document, value range from ``volume``."""
    doc: dict[str, Any] = result.to_dict()
    doc["schema_version"] = _INFO_SCHEMA_VERSION
    from shearcast.io.dicom import value_report

    entry = info.to_dict()
    entry["value_range"] = value_report(volume)
    doc["series"] = [entry]
    return doc


def _save_thumbnail(image: np.ndarray, path: Path) -> None:
    from PIL import Image

    im = Image.fromarray(np.ascontiguousarray(image))
    im.thumbnail((_THUMB_SIDE, _THUMB_SIDE))
    if im.mode not in ("L", "RGB", "RGBA"):
        im = im.convert("RGBA")
    with atomic_path(path) as tmp:
        im.save(tmp, format="PNG")


def _slice_thumbnail(volume: Any) -> np.ndarray:
    from shearcast.slices import apply_window, reslice, resolve_window

    image, _ = reslice(volume, "axial")
    return apply_window(image, *resolve_window(volume))


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return f"{type(exc).__name__}: {text}"


def process_series(task: SeriesTask) -> SeriesResult:
    """Convert one series; never raises for a bad series (the result says what failed).

    Writes ``info.json``, the renderings, the slices and the thumbnail, then the
    done-marker last; each file atomically.
    """
    from shearcast.io.dicom import load_series, scan
    from shearcast.recipe import select_series

    start = time.perf_counter()
    out = Path(task.out_dir)
    base: dict[str, Any] = {
        "key": task.key,
        "uid": task.uid,
        "source": task.source,
        "config_hash": task.config_hash,
    }
    facts: dict[str, Any] = {}
    outputs: list[str] = []
    try:
        with warnings.catch_warnings():
            # Geometry notes go into info.json; they need not interrupt the batch's output.
            warnings.simplefilter("ignore")
            scanned = scan(list(task.files))
            info = (scanned.series[0] if len(scanned.series) == 1
                    else select_series(scanned.series, task.uid))  # fmt: skip
            facts = {"modality": info.modality, "description": info.description,
                     "n_images": info.n_images, "shape": tuple(info.shape)}  # fmt: skip
            volume = load_series(info, threads=task.threads)
        write_text_atomic(
            out / "info.json", json.dumps(_info_document(scanned, info, volume), indent=1) + "\n"
        )
        outputs.append("info.json")
        thumb_source: np.ndarray | None = None
        if task.recipe_json is not None:
            recipe = Recipe.from_json(task.recipe_json)
            for path in run_recipe(recipe, volume, out / "renders", threads=task.threads):
                outputs.append(path.relative_to(out).as_posix())
            first = out / "renders" / recipe.output_names()[0]
            from PIL import Image

            with Image.open(first) as im:
                thumb_source = np.asarray(im.convert("RGBA"))
        if task.slices is not None:
            from shearcast.slices import export_slices

            for path in export_slices(volume, out / "slices", **task.slices):
                outputs.append(path.relative_to(out).as_posix())
        _save_thumbnail(
            thumb_source if thumb_source is not None else _slice_thumbnail(volume),
            out / "thumb.png",
        )
        result = SeriesResult(
            **base, **facts, status="ok", outputs=tuple(outputs), thumbnail="thumb.png",
            seconds=round(time.perf_counter() - start, 3),
        )  # fmt: skip
    except Exception as exc:  # a bad series is a result, not a crash of the batch
        result = SeriesResult(
            **base, **facts, status="error", outputs=tuple(outputs), error=_one_line(exc),
            seconds=round(time.perf_counter() - start, 3), this_run="failed",
        )  # fmt: skip
    write_text_atomic(out / MARKER_NAME, json.dumps(result.to_marker(), indent=1) + "\n")
    return result


# -- the whole run ------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class BatchResult:
    """Summary of a :func:`run_batch` call."""

    out_dir: Path
    series: tuple[SeriesResult, ...]
    index_csv: Path
    index_html: Path
    seconds: float

    @property
    def processed(self) -> int:
        """Series converted in this run (successfully or not)."""
        return sum(r.this_run != "skipped" for r in self.series)

    @property
    def skipped(self) -> int:
        """Series whose outputs were already complete."""
        return sum(r.this_run == "skipped" for r in self.series)

    @property
    def failed(self) -> int:
        """Series whose status is ``"error"`` (this run or recorded earlier)."""
        return sum(r.status == "error" for r in self.series)


def _config_hash(recipe_json: str | None, slices: Mapping[str, Any] | None) -> str:
    doc = json.dumps({"recipe": recipe_json, "slices": slices, "version": __version__},
                     sort_keys=True, default=list)  # fmt: skip
    return hashlib.sha256(doc.encode()).hexdigest()[:16]


def _read_marker(out: Path, config_hash: str) -> SeriesResult | None:
    try:
        doc = json.loads((out / MARKER_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if doc.get("marker_version") != _MARKER_VERSION or doc.get("config_hash") != config_hash:
        return None
    result = SeriesResult.from_marker(doc)
    # Trust the marker only while every output it lists is still there.
    if not all((out / rel).is_file() for rel in (*result.outputs, result.thumbnail) if rel):
        return None
    return result


def _remove_temp_files(out_dir: Path) -> None:
    for path in out_dir.rglob(f"*{TEMP_MARKER}*"):
        with contextlib.suppress(OSError):
            path.unlink()


def _check_slices(slices: Mapping[str, Any] | None) -> dict[str, Any] | None:
    if slices is None:
        return None
    from shearcast.slices import FORMATS, parse_planes

    options = dict(slices)
    known = {"planes", "window", "preset", "every", "format", "size", "letters", "raw16"}
    unknown = sorted(set(options) - known)
    if unknown:
        raise ParameterError(
            f"unknown slice option(s) {', '.join(unknown)}; valid: {', '.join(sorted(known))}"
        )
    options["planes"] = list(parse_planes(options.get("planes", "axial")))
    if options.get("format", "png") not in FORMATS:
        raise ParameterError(
            f"slice format must be one of {', '.join(FORMATS)}; got {options['format']!r}"
        )
    return options


class Progress:
    """A one-line progress bar (counts, elapsed time, ETA) on a stream.

    On a terminal the line is redrawn in place; otherwise one line is printed per finished
    series, so logs stay readable.
    """

    def __init__(self, total: int, *, skipped: int = 0, stream: IO[str] | None = None,
                 enabled: bool = True) -> None:  # fmt: skip
        self.total = total
        self.skipped = skipped
        self.done = 0
        self.failed = 0
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()

    @staticmethod
    def _clock(seconds: float) -> str:
        s = round(seconds)
        return (
            f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
            if s >= 3600
            else f"{s // 60}:{s % 60:02d}"
        )

    def line(self) -> str:
        """The current status line."""
        finished = self.skipped + self.done
        width = 24
        filled = width * finished // self.total if self.total else width
        elapsed = time.perf_counter() - self.start
        remaining = self.total - finished
        if self.done and remaining:
            eta = self._clock(elapsed / self.done * remaining)
        else:
            eta = "0:00" if not remaining else "--:--"
        extra = [f"{self.failed} failed"] if self.failed else []
        if self.skipped:
            extra.append(f"{self.skipped} skipped")
        counts = f" ({', '.join(extra)})" if extra else ""
        return (f"batch [{'#' * filled}{'.' * (width - filled)}] {finished}/{self.total} series"
                f"{counts}, {self._clock(elapsed)} elapsed, ETA {eta}")  # fmt: skip

    def update(self, result: SeriesResult | None = None) -> None:
        """Count a finished series (None: just draw)."""
        if result is not None:
            self.done += 1
            self.failed += result.status == "error"
        if not self.enabled:
            return
        if self.tty:
            self.stream.write("\r" + self.line())
        else:
            note = "" if result is None else f"  {result.status} {result.key}"
            self.stream.write(self.line() + note + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the line on a terminal."""
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _ignore_sigint() -> None:
    # Workers leave Ctrl-C to the parent, which cancels and stops them cleanly.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_serial(tasks: Sequence[SeriesTask]) -> Iterator[SeriesResult]:
    for task in tasks:
        yield process_series(task)


def _worker_died(task: SeriesTask, exc: BaseException) -> SeriesResult:
    """The result of a task whose worker failed (not the series)."""
    # No marker: a series whose worker died is retried by the next run.
    return SeriesResult(key=task.key, uid=task.uid, source=task.source, status="error",
                        error=f"worker failed: {_one_line(exc)}", this_run="failed",
                        config_hash=task.config_hash)  # fmt: skip


def _terminate(executor: cf.ProcessPoolExecutor) -> None:
    """Cancel what has not started and stop the workers now (Ctrl-C)."""
    terminate = getattr(executor, "terminate_workers", None)  # Python >= 3.14
    if terminate is not None:
        executor.shutdown(wait=False, cancel_futures=True)
        terminate()
        return
    # Before 3.14 the only handle on the worker processes is the executor's process table,
    # which shutdown() clears: take it first.
    processes = list((getattr(executor, "_processes", None) or {}).values())
    executor.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(Exception):
            process.terminate()
    for process in processes:
        with contextlib.suppress(Exception):
            process.join(5)
    # The executor's manager thread now sees its workers gone and closes its wake-up pipe.
    # Wait for it: otherwise the interpreter's exit hook (concurrent.futures' _python_exit)
    # can write to that pipe while the thread closes it and print an OSError traceback.
    manager = getattr(executor, "_executor_manager_thread", None)
    if manager is not None:
        with contextlib.suppress(Exception):
            manager.join(10)


def _run_pool(tasks: Sequence[SeriesTask], workers: int) -> Iterator[SeriesResult]:
    pending = list(tasks)
    attempts = dict.fromkeys((t.key for t in tasks), 0)
    while pending:
        ctx = multiprocessing.get_context("spawn")
        executor = cf.ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=ctx,
                                          initializer=_ignore_sigint)  # fmt: skip
        retry: list[SeriesTask] = []
        try:
            futures = {executor.submit(process_series, t): t for t in pending}
            for future in cf.as_completed(futures):
                task = futures[future]
                try:
                    yield future.result()
                except cf.process.BrokenProcessPool as exc:
                    # A worker died (killed, out of memory): every unfinished future fails.
                    # Each task gets one more try in a fresh pool before it counts as failed.
                    attempts[task.key] += 1
                    if attempts[task.key] < 2:
                        retry.append(task)
                    else:
                        yield _worker_died(task, exc)
                except Exception as exc:  # the task could not run there (e.g. an import failed)
                    yield _worker_died(task, exc)
        except BaseException:
            _terminate(executor)
            raise
        executor.shutdown(wait=True)
        pending = retry


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError as exc:
        raise DependencyError(
            "running a batch on a Dask cluster (--scheduler) needs dask.distributed, the "
            f"optional extra 'batch': pip install 'shearcast[batch]' ({exc})"
        ) from None
    return distributed


def _run_dask(tasks: Sequence[SeriesTask], scheduler: Any) -> Iterator[SeriesResult]:
    distributed = _import_distributed()
    client = (
        scheduler if isinstance(scheduler, distributed.Client) else distributed.Client(scheduler)
    )
    own_client = client is not scheduler
    futures: list[Any] = []
    try:
        futures = [
            client.submit(
                process_series, t, key=f"shearcast-batch-{t.config_hash}-{t.key}", pure=False
            )
            for t in tasks
        ]
        by_key = {f.key: t for f, t in zip(futures, tasks, strict=True)}
        for future in distributed.as_completed(futures):
            try:
                yield future.result()
            except Exception as exc:  # the worker was lost, or the task could not run there
                yield _worker_died(by_key[future.key], exc)
    except BaseException:
        with contextlib.suppress(Exception):
            client.cancel(futures)
        raise
    finally:
        if own_client:
            with contextlib.suppress(Exception):
                client.close()


def _relative(path: str, root: Path) -> str:
    with contextlib.suppress(ValueError):
        return Path(path).resolve().relative_to(root).as_posix() or "."
    return path


def run_batch(
    root: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    recipe: Recipe | None = None,
    render: bool = True,
    slices: Mapping[str, Any] | None = None,
    workers: int | None = None,
    scheduler: Any = None,
    threads: int | None = None,
    retry_failed: bool = False,
    progress: bool | IO[str] = False,
    on_result: Callable[[SeriesResult], None] | None = None,
) -> BatchResult:
    """Convert every series under ``root`` (see the module docstring for the layout).

    Parameters
    ----------
    root : path
        Folder searched recursively for DICOM series (or a DICOMDIR / file).
    out_dir : path
        Output folder; created if missing; a previous run's outputs are reused.
    recipe : Recipe, optional
        Renderings per series; default ``Recipe(size=(256, 256))`` (anterior view, the
        modality's default preset). Its series selector is not used: every series is rendered.
    render : bool
        False renders nothing (slices and info only).
    slices : mapping, optional
        Export slices with these :func:`shearcast.slices.export_slices` options
        (``planes``, ``window``, ``preset``, ``every``, ``format``, ``size``, ``letters``,
        ``raw16``); None (default) exports none.
    workers : int, optional
        Local worker processes; default the CPU count; 0 runs in this process.
    scheduler : str or distributed.Client, optional
        Address of a Dask scheduler (``tcp://host:8786``) or a client; overrides ``workers``.
    threads : int, optional
        Load/render threads per series; default: CPU count / workers locally, 1 on Dask.
    retry_failed : bool
        Redo series recorded as failed by an earlier run.
    progress : bool or text stream
        Draw a progress bar on stderr (True) or on the given stream.
    on_result : callable, optional
        Called with each :class:`SeriesResult` as it arrives (skipped ones included).

    Returns
    -------
    BatchResult

    Raises
    ------
    DependencyError
        ``scheduler`` given but dask.distributed is not installed.
    KeyboardInterrupt
        After Ctrl-C: pending series are cancelled, workers stopped, the index written for
        what finished, and no partial file is left.
    """
    from shearcast.io.dicom import scan

    start = time.perf_counter()
    root_path = Path(root).resolve()
    out = Path(out_dir)
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 0
    ):
        raise ParameterError(f"workers must be a non-negative integer; got {workers!r}")
    if recipe is not None and not isinstance(recipe, Recipe):
        raise ParameterError(
            f"recipe must be a shearcast.recipe.Recipe, got {type(recipe).__name__}"
        )
    if scheduler is not None:
        _import_distributed()  # fail before scanning when the extra is missing
    slice_options = _check_slices(slices)
    recipe_json = None if not render else (recipe or Recipe(size=(256, 256))).to_json(indent=None)
    config_hash = _config_hash(recipe_json, slice_options)
    cpu = os.cpu_count() or 1
    n_workers = cpu if workers is None else workers
    if threads is None:
        threads = 1 if scheduler is not None else max(1, cpu // max(n_workers, 1))

    out.mkdir(parents=True, exist_ok=True)
    _remove_temp_files(out)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        found = scan(root_path)
    tasks: list[SeriesTask] = []
    results: dict[str, SeriesResult] = {}
    order: list[str] = []
    for info in found.series:
        key = series_key(info.uid)
        order.append(key)
        folder = os.path.commonpath([os.path.dirname(f) for f in info.files])
        task = SeriesTask(
            key=key, uid=info.uid, files=tuple(info.files), out_dir=str(out / key),
            recipe_json=recipe_json, slices=slice_options, config_hash=config_hash,
            threads=threads, source=_relative(folder, root_path),
        )  # fmt: skip
        previous = _read_marker(out / key, config_hash)
        if previous is not None and not (retry_failed and previous.status == "error"):
            results[key] = previous
        else:
            tasks.append(task)

    bar = Progress(len(order), skipped=len(results), enabled=bool(progress),
                   stream=progress if not isinstance(progress, bool) else None)  # fmt: skip
    for skipped in results.values():
        if on_result is not None:
            on_result(skipped)
    bar.update()
    runner: Iterable[SeriesResult]
    if not tasks:
        runner = ()
    elif scheduler is not None:
        runner = _run_dask(tasks, scheduler)
    elif n_workers == 0:
        runner = _run_serial(tasks)
    else:
        runner = _run_pool(tasks, n_workers)
    try:
        for result in runner:
            results[result.key] = result
            bar.update(result)
            if on_result is not None:
                on_result(result)
    finally:
        bar.close()
        _remove_temp_files(out)
        rows = [results[k] for k in order if k in results]
        index_csv, index_html = _write_index(out, rows, found, root_path)
    return BatchResult(out_dir=out, series=tuple(rows), index_csv=index_csv, index_html=index_html,
                       seconds=time.perf_counter() - start)  # fmt: skip


# -- index ------------------------------------------------------------------------------


def _row(result: SeriesResult) -> dict[str, Any]:
    prefix = f"{result.key}/"
    renders = [o for o in result.outputs if o.startswith("renders/")]
    return {
        "key": result.key,
        "status": result.status,
        "this_run": result.this_run,
        "uid": result.uid,
        "modality": result.modality,
        "description": result.description,
        "n_images": result.n_images,
        "shape": "x".join(str(n) for n in result.shape),
        "source": result.source,
        "info": prefix + "info.json" if "info.json" in result.outputs else "",
        "thumbnail": prefix + result.thumbnail if result.thumbnail else "",
        "renders": ";".join(prefix + o for o in renders),
        "slices": sum(o.startswith("slices/") for o in result.outputs),
        "error": result.error,
        "seconds": f"{result.seconds:.3f}",
    }


def _write_index(
    out: Path, rows: Sequence[SeriesResult], found: Any, root: Path
) -> tuple[Path, Path]:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=INDEX_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow(_row(r))
    index_csv = write_text_atomic(out / "index.csv", buffer.getvalue())
    index_html = write_text_atomic(out / "index.html", _gallery(rows, found, root))
    return index_csv, index_html


_GALLERY_CSS = """
body { font-family: sans-serif; background: #111; color: #ddd; margin: 1em; }
.grid { display: flex; flex-wrap: wrap; gap: 12px; }
.card { width: 180px; background: #222; padding: 8px; border-radius: 6px; font-size: 12px; }
.card.error { background: #411; }
.card img { max-width: 160px; max-height: 160px; display: block; margin: auto; }
.card h2 { font-size: 13px; margin: 6px 0 2px; }
.uid { word-break: break-all; color: #999; }
.error { color: #f88; }
.none { height: 80px; line-height: 80px; text-align: center; color: #777; }
a { color: #8cf; }
"""


def _card(r: SeriesResult) -> str:
    esc = html.escape
    row = _row(r)
    if row["thumbnail"]:
        image = f'<img src="{esc(row["thumbnail"])}" alt="{esc(r.key)}">'
        thumb = f'<a href="{esc(row["info"])}">{image}</a>' if row["info"] else image
    else:
        thumb = '<div class="none">no image</div>'
    links = " ".join(
        f'<a href="{esc(r.key)}/{esc(o)}">{esc(Path(o).name)}</a>' for o in r.outputs[:12]
    )
    more = f" (+{len(r.outputs) - 12} more)" if len(r.outputs) > 12 else ""
    error = f'<p class="error">{esc(r.error)}</p>' if r.error else ""
    return "".join([
        f'<div class="card {esc(r.status)}">{thumb}',
        f"<h2>{esc(r.modality)} {esc(r.description)}</h2>",
        f'<p class="uid">{esc(r.uid)}</p>',
        f"<p>{r.n_images} images {esc(row['shape'])} · {esc(r.source)}</p>",
        f'{error}<p class="links">{links}{more}</p></div>',
    ])  # fmt: skip


def _gallery(rows: Sequence[SeriesResult], found: Any, root: Path) -> str:
    esc = html.escape
    ok = sum(r.status == "ok" for r in rows)
    skipped_files = found.skipped if found is not None else 0
    title = esc(str(root))
    summary = (
        f"{len(rows)} series: {ok} converted, {len(rows) - ok} failed; "
        f"{skipped_files} files skipped by the scan."
    )
    cards = "\n".join(_card(r) for r in rows)
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>shearcast batch: {title}</title>\n<style>{_GALLERY_CSS}</style></head><body>\n"
        f"<h1>{title}</h1>\n<p>{summary} "
        f'<a href="index.csv">index.csv</a> · shearcast {esc(__version__)}</p>\n'
        f'<div class="grid">\n{cards}\n</div></body></html>\n'
    )
