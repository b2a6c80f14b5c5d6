"""``canopycorr replay --spawn``: the viewer is the one installed beside this interpreter, found
whether or not its environment is on PATH; without one, one line says so."""

from __future__ import annotations

import os
import sysconfig
from pathlib import Path

import pytest
from replay_fixtures import sim_drive

from replay import rerun_log
from replay.cli import main
from replay.rerun_log import ViewerError, viewer_executable


def test_the_viewer_beside_the_interpreter_is_found_without_path(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", "")  # nothing to find there: the interpreter's scripts folder it is
    found = viewer_executable()
    assert found == Path(sysconfig.get_path("scripts")) / ("rerun.exe" if os.name == "nt" else "rerun")
    assert os.access(found, os.X_OK)


def test_no_viewer_anywhere_is_one_clear_line(
    sim_cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    drive = sim_drive(sim_cache, "site1")
    monkeypatch.setenv("PATH", str(tmp_path))  # an empty folder
    monkeypatch.setattr(rerun_log.sysconfig, "get_path", lambda name: str(tmp_path))
    with pytest.raises(ViewerError, match="no Rerun viewer to spawn"):
        viewer_executable()
    code = main(["replay", str(drive), "--spawn", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "no Rerun viewer to spawn" in err[0] and "Traceback" not in err[0]
