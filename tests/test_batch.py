# SPDX-License-Identifier: BSD-3-Clause
"""Tests for shearcast.batch and ``shearcast batch``: index, resumability, interruption, Dask."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from PIL import Image

from shearcast._atomic import TEMP_MARKER
from shearcast.batch import MARKER_NAME, DependencyError, run_batch, series_key
from shearcast.camera import Camera
from shearcast.cli import main
from shearcast.recipe import Recipe

RECIPE = Recipe(size=(64, 64), cameras={"front": Camera(), "left": Camera.standard("left")})
SLICES = {"planes": "axial", "every": 10, "size": (64, 64)}


def _copy_series(src: Path, dst: Path, n: int | None = None, **changes: object) -> str:
    """Copy (the first n) files of a series under a new SeriesInstanceUID; return it."""
    import pydicom
    from pydicom.uid import generate_uid

    dst.mkdir(parents=True, exist_ok=True)
    uid = generate_uid()
    for f in sorted(src.iterdir())[:n]:
        ds = pydicom.dcmread(f)
        ds.SeriesInstanceUID = uid
        ds.SOPInstanceUID = generate_uid()
        for keyword, value in changes.items():
            setattr(ds, keyword, value)
        ds.save_as(dst / f"{uid[-6:]}_{f.name}")
    return uid


@pytest.fixture(scope="module")
def study(
    tmp_path_factory: pytest.TempPathFactory, sample_ct_dir: Path, sample_mr_dir: Path
) -> Path:
    """good/ct and good/mr (the samples), mixed/ (a CT and an MR series in one folder) and
    broken/ (headers promise 300 rows, the pixel data holds 256)."""
    root = tmp_path_factory.mktemp("study")
    for name, src in (("ct", sample_ct_dir), ("mr", sample_mr_dir)):
        (root / "good" / name).mkdir(parents=True)
        for f in src.iterdir():
            os.symlink(f, root / "good" / name / f.name)
    _copy_series(sample_ct_dir, root / "mixed", n=6)
    _copy_series(sample_mr_dir, root / "mixed", n=6)
    _copy_series(sample_mr_dir, root / "broken", n=5, Rows=300)
    (root / "notes.txt").write_text("not DICOM")
    return root


@pytest.fixture(scope="module")
def local_run(study: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The reference run: two local worker processes."""
    out = tmp_path_factory.mktemp("local")
    run_batch(study, out, recipe=RECIPE, slices=SLICES, workers=2)
    return out


def _files(out: Path) -> dict[str, bytes]:
    """Every output file's bytes, except the markers and the index (which hold timings)."""
    return {
        p.relative_to(out).as_posix(): p.read_bytes()
        for p in sorted(out.rglob("*"))
        if p.is_file() and p.name != MARKER_NAME and not p.name.startswith("index.")
    }


def _index(out: Path) -> list[dict[str, str]]:
    with (out / "index.csv").open(newline="") as f:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(f)]


def _assert_no_partial_files(out: Path) -> None:
    assert not [p for p in out.rglob("*") if TEMP_MARKER in p.name]
    for p in out.rglob("*.png"):
        with Image.open(p) as im:
            im.load()  # a truncated file raises here


def test_index_lists_good_mixed_and_broken_series(local_run: Path, study: Path) -> None:
    rows = _index(local_run)
    assert len(rows) == 5
    by_status = {s: [r for r in rows if r["status"] == s] for s in ("ok", "error")}
    assert len(by_status["ok"]) == 4 and len(by_status["error"]) == 1
    (broken,) = by_status["error"]
    assert broken["source"] == "broken" and "truncated Pixel Data" in broken["error"]
    assert broken["renders"] == "" and broken["this_run"] == "failed"
    assert sorted(r["source"] for r in by_status["ok"]) == ["good/ct", "good/mr", "mixed", "mixed"]
    assert sorted(r["modality"] for r in by_status["ok"]) == ["CT", "CT", "MR", "MR"]
    for row in by_status["ok"]:
        key = row["key"]
        assert key == series_key(row["uid"])
        assert row["renders"].split(";") == [f"{key}/renders/front.png", f"{key}/renders/left.png"]
        with Image.open(local_run / key / "renders" / "front.png") as im:
            assert im.size == (64, 64)
        info = json.loads((local_run / row["info"]).read_text())
        assert info["schema_version"] == 1 and info["series"][0]["uid"] == row["uid"]
        entry = info["series"][0]
        assert entry["n_images"] == int(row["n_images"])
        assert entry["value_range"]["loaded_shape"] == entry["corrected_shape"]
        assert int(row["slices"]) == len(list((local_run / key / "slices").glob("axial_*.png"))) > 0
        assert (local_run / row["thumbnail"]).is_file()
    gallery = (local_run / "index.html").read_text()
    assert all(r["uid"] in gallery for r in rows) and "truncated Pixel Data" in gallery
    assert (
        gallery.count('<div class="card ok">') == 4
        and gallery.count('<div class="card error">') == 1
    )
    _assert_no_partial_files(local_run)


def test_second_run_does_no_work(
    local_run: Path, study: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    before = {
        p: p.stat().st_mtime_ns for p in local_run.rglob("*") if not p.name.startswith("index.")
    }

    def no_work(task: object) -> None:
        raise AssertionError(f"a finished series was processed again: {task}")

    monkeypatch.setattr("shearcast.batch.process_series", no_work)
    result = run_batch(study, local_run, recipe=RECIPE, slices=SLICES, workers=0)
    assert result.processed == 0 and result.skipped == 5 and result.failed == 1
    after = {
        p: p.stat().st_mtime_ns for p in local_run.rglob("*") if not p.name.startswith("index.")
    }
    assert after == before
    assert {r["this_run"] for r in _index(local_run)} == {"skipped"}


def test_only_what_is_missing_or_changed_is_redone(
    study: Path, local_run: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    first = run_batch(study, out, recipe=RECIPE, workers=0)
    ok = next(r for r in first.series if r.status == "ok")
    (out / ok.key / "renders" / "left.png").unlink()
    again = run_batch(study, out, recipe=RECIPE, workers=0)
    assert [r.key for r in again.series if r.this_run != "skipped"] == [ok.key]
    assert (out / ok.key / "renders" / "left.png").read_bytes() == (
        local_run / ok.key / "renders" / "left.png"
    ).read_bytes()
    retried = run_batch(study, out, recipe=RECIPE, workers=0, retry_failed=True)
    assert [r.this_run for r in retried.series if r.this_run != "skipped"] == ["failed"]
    changed = run_batch(study, out, recipe=Recipe(size=(32, 32)), workers=0)
    assert changed.processed == 5  # another recipe: every series is redone


def test_interrupted_write_leaves_no_partial_file(
    study: Path, local_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "out"
    original = Image.Image.save
    calls = {"n": 0}

    def save_then_die(self: Image.Image, fp: object, *args: object, **kwargs: object) -> None:
        calls["n"] += 1
        if calls["n"] == 4:  # half-way through the second series: die while writing a file
            assert isinstance(fp, Path) and TEMP_MARKER in fp.name
            fp.write_bytes(b"\x89PNG\r\n\x1a\n half a file")
            raise KeyboardInterrupt
        original(self, fp, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(Image.Image, "save", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        run_batch(study, out, recipe=RECIPE, slices=SLICES, workers=0)
    _assert_no_partial_files(out)
    markers = list(out.rglob(MARKER_NAME))
    assert len(markers) < 5  # the interrupted series has no marker
    monkeypatch.setattr(Image.Image, "save", original)
    result = run_batch(study, out, recipe=RECIPE, slices=SLICES, workers=0)
    assert result.skipped == len(markers) and result.processed == 5 - len(markers)
    assert _files(out) == _files(local_run)


def _worker_pids(pid: int) -> list[int]:
    """The pool's worker processes among ``pid``'s children (not the resource tracker)."""
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        for child in (task / "children").read_text().split():
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
            if b"spawn_main" in cmdline and b"resource_tracker" not in cmdline:
                kids.append(int(child))
    return kids


def _gone(pid: int, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return True
        if state in ("Z", "X"):
            return True
        time.sleep(0.05)
    return False


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_ctrl_c_stops_cleanly(study: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "shearcast", "batch", str(study), "-o", str(out),
           "--workers", "2", "--slices", "--slices-plane", "all", "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not list(out.rglob(MARKER_NAME)) and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        workers = _worker_pids(proc.pid)
        assert workers, "no worker processes were started"
        # What a terminal does on Ctrl-C: SIGINT to every process of the foreground group.
        os.killpg(proc.pid, signal.SIGINT)
        _stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr
    # The pool was shut down: no worker outlives the command.
    assert all(_gone(pid) for pid in workers)
    _assert_no_partial_files(out)
    assert len(list(out.rglob(MARKER_NAME))) < 5 and (out / "index.csv").is_file()


def test_local_cluster_gives_the_local_outputs(
    study: Path, local_run: Path, tmp_path: Path
) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:  # fmt: skip
        result = run_batch(study, tmp_path / "dask", recipe=RECIPE, slices=SLICES,
                           scheduler=cluster.scheduler_address)  # fmt: skip
    assert result.processed == 5 and result.failed == 1
    assert _files(tmp_path / "dask") == _files(local_run)
    assert sorted(_index(tmp_path / "dask"), key=str) == sorted(
        [
            {**r, "this_run": "failed" if r["status"] == "error" else "done"}
            for r in _index(local_run)
        ],
        key=str,
    )


def test_missing_dask_is_a_clear_error(study: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                       capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(DependencyError, match=r"shearcast\[batch\]"):
        run_batch(study, tmp_path, scheduler="tcp://127.0.0.1:1")
    assert main(["batch", str(study), "-o", str(tmp_path), "--scheduler", "tcp://127.0.0.1:1"]) == 1
    assert "pip install 'shearcast[batch]'" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # nothing was scanned or written


def test_cli_batch_with_recipe_file_and_progress(
    study: Path, local_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    recipe_file = RECIPE.save(tmp_path / "recipe.json")
    out = tmp_path / "cli"
    argv = ["batch", str(study), "-o", str(out), "--recipe", str(recipe_file), "--workers", "0",
            "--slices", "--slices-every", "10", "--slices-size", "64x64"]  # fmt: skip
    assert main(argv) == 1  # one series failed
    captured = capsys.readouterr()
    assert "5 series: 5 converted now, 0 already done, 1 failed" in captured.out
    assert "5/5 series (1 failed)" in captured.err and "ETA" in captured.err
    assert "failed" in captured.err and "truncated Pixel Data" in captured.err
    assert _files(out) == _files(local_run)
    assert main([*argv, "--no-progress"]) == 1
    assert "0 converted now, 5 already done, 1 failed" in capsys.readouterr().out


def test_progress_line() -> None:
    from shearcast.batch import Progress, SeriesResult

    stream = io.StringIO()
    bar = Progress(4, skipped=1, stream=stream)
    bar.update(SeriesResult(key="a", uid="a", status="ok"))
    bar.update(SeriesResult(key="b", uid="b", status="error"))
    lines = stream.getvalue().splitlines()
    assert lines[-1].startswith("batch [##################......] 3/4 series (1 failed, 1 skipped)")
    assert "ETA" in lines[-1]


def test_bad_options(study: Path, tmp_path: Path) -> None:
    from shearcast import ParameterError

    with pytest.raises(ParameterError, match="workers"):
        run_batch(study, tmp_path, workers=-1)
    with pytest.raises(ParameterError, match="unknown slice option"):
        run_batch(study, tmp_path, slices={"plane": "axial"})
    with pytest.raises(SystemExit):
        main(["batch", str(study), "-o", str(tmp_path), "--workers", "x"])
