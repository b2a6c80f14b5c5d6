"""``canopycorr batch --engine ray`` on one local Ray instance (2 cores, started and stopped once
for the module): four simulated drives and a corrupt file, a worker killed mid-drive, goldens."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from batch_fixtures import CLI_OPTIONS, Corpus, assert_batch_outputs, make_corpus

from replay.batch.task import KILL_ONCE_ENV
from replay.cli import main

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'canopycorr[ray]')")

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]


@pytest.fixture(scope="module")
def ray_instance() -> Iterator[Any]:
    """A local instance the batches join (they leave an instance they did not start running)."""
    ray.init(
        num_cpus=2,
        num_gpus=0,
        include_dashboard=False,
        object_store_memory=128 * 1024 * 1024,
        log_to_driver=False,
        logging_level="warning",
    )
    try:
        yield ray
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def corpus(sim_cache: Path, tmp_path_factory: pytest.TempPathFactory) -> Corpus:
    return make_corpus(sim_cache, tmp_path_factory.mktemp("batch-ray-drives"))


def test_ray_batch_equals_single_drive_replays(
    ray_instance: Any, corpus: Corpus, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    killed = corpus.names[2]
    monkeypatch.setenv(KILL_ONCE_ENV, killed)  # its first attempt dies: Ray retries it
    out = tmp_path / "out"
    code = main(["batch", "replay", str(corpus.folder), "--out", str(out), "--engine", "ray", *CLI_OPTIONS])
    assert code == 1  # the corrupt file
    assert ray.is_initialized()  # the batch joined the running instance and left it running
    assert_batch_outputs(out, corpus, killed=killed)


def test_ray_batch_check_passes_on_the_corpus_goldens(
    ray_instance: Any, corpus: Corpus, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    goldens = corpus.write_goldens(tmp_path / "golden")
    drives = [str(corpus.folder / f"{n}.mcap") for n in corpus.names]
    code = main(["batch", "check", *drives, "--golden-dir", str(goldens), "--engine", "ray", "--quiet"])
    printed = capsys.readouterr().out
    assert code == 0, printed
    for name in corpus.names:
        assert f"{name}: {corpus.reference[name].height} rows match" in printed
