"""recorder.startup: start-up imports made with the collector paused, then frozen."""

from __future__ import annotations

import gc
import importlib
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from recorder.startup import imports_frozen


@pytest.fixture(autouse=True)
def _collector_as_found() -> Iterator[None]:
    enabled = gc.isenabled()
    try:
        yield
    finally:
        gc.unfreeze()  # what a test froze goes back to the collector
        if enabled:
            gc.enable()
        else:
            gc.disable()


def _new_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str) -> str:
    """A module no process has imported yet, on the path."""
    (tmp_path / f"{name}.py").write_text("VALUE = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    return name


def test_the_block_runs_paused_and_what_it_made_is_frozen(tmp_path, monkeypatch) -> None:
    name = _new_module(tmp_path, monkeypatch, "startup_probe_first")
    gc.enable()
    gc.unfreeze()
    with imports_frozen():
        assert not gc.isenabled()
        importlib.import_module(name)
        made = [[i] for i in range(1000)]  # containers the collector tracks
    assert gc.isenabled()
    assert gc.get_freeze_count() >= len(made)


def test_a_block_that_imports_nothing_new_freezes_nothing() -> None:
    # A batch worker runs the replay again and again: what earlier drives left must stay
    # collectable, so the second time round (its modules loaded) nothing is frozen.
    gc.enable()
    gc.unfreeze()
    with imports_frozen():
        import recorder.startup  # noqa: F401  (loaded already)

        left = [[i] for i in range(1000)]
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0 and left


def test_a_paused_collector_stays_paused() -> None:
    gc.disable()
    with imports_frozen():
        pass
    assert not gc.isenabled()


def test_an_error_in_the_block_still_resumes_the_collector() -> None:
    gc.enable()
    with pytest.raises(ImportError), imports_frozen():
        raise ImportError("no such module")
    assert gc.isenabled()


def test_the_fork_servers_preload_leaves_the_workers_modules_frozen() -> None:
    # What the fork server imports (replay.process_context.PRELOAD), in a fresh interpreter.
    code = (
        "import gc, sys\n"
        "from replay.process_context import PRELOAD\n"
        "for name in PRELOAD: __import__(name)\n"
        "print(gc.isenabled(), gc.get_freeze_count(), 'replay.tree_worker' in sys.modules, "
        "'replay.decode_worker' in sys.modules, 'rerun' in sys.modules)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    enabled, frozen, tree, decode, rerun = done.stdout.split()
    assert (enabled, tree, decode, rerun) == ("True", "True", "True", "False")
    assert int(frozen) > 10_000  # numpy, scipy, the pipeline: tens of thousands of objects


def test_an_interpreter_that_exits_the_normal_way_frees_what_was_frozen() -> None:
    # velodyne-decoder (nanobind) reports at shutdown every object of its own still alive: one
    # kept frozen would be reported leaked. The decoder the replay holds, made and dropped.
    code = (
        "from recorder.startup import imports_frozen\n"
        "with imports_frozen():\n"
        "    import velodyne_decoder as vd\n"
        "    config = vd.Config()\n"
        "del config\n"
        "raise SystemExit(3)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 3
    assert "leaked" not in done.stderr, done.stderr
