"""The recording stream is made whole before a stop is raised (replay.rerun_log.new_recording)."""

from __future__ import annotations

import signal
from typing import Any

import pytest
import rerun as rr

from recorder.stopping import STOP, Interrupted
from replay import rerun_log


def test_a_stop_inside_the_sdks_constructor_is_raised_once_the_stream_is_whole(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    made: list[rr.RecordingStream] = []

    class Stream(rr.RecordingStream):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            STOP._handle(signal.SIGTERM, None)  # the signal lands before the SDK has its handle
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(rerun_log.rr, "RecordingStream", Stream)
    STOP.reset()
    STOP.raise_on_stop()
    try:
        with pytest.raises(Interrupted) as raised:
            rerun_log.new_recording("canopycorr_test", recording_id="stop-inside")
    finally:
        STOP.reset()
    assert raised.value.exit_code == 143
    (stream,) = made  # whole: the finaliser finds what it frees, so it prints no traceback
    assert stream.to_native() is not None
