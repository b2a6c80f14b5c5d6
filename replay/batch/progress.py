"""One live status line on stderr across a batch: drives done/total, trees/s, ETA.

The ETA scales the time so far by the bytes of drive still to go (drives differ in length).
"""

from __future__ import annotations

import sys
import time
from typing import Any

from replay.batch.task import DriveOutcome


class BatchProgress:
    """``done(outcome)`` after each drive; ``close()`` at the end. ``enabled=False``: silent."""

    def __init__(
        self, total_drives: int, total_bytes: int, *, enabled: bool = True, desc: str = "batch"
    ) -> None:
        self.total_bytes = max(total_bytes, 1)
        self.bytes_done = 0
        self.trees = 0
        self.failed = 0
        self._start = time.monotonic()
        self._bar: Any = None
        if enabled:
            from tqdm import tqdm

            self._bar = tqdm(
                total=total_drives,
                unit="drive",
                desc=desc,
                file=sys.stderr,
                dynamic_ncols=True,
                bar_format="{desc} {n_fmt}/{total_fmt} drives [{elapsed}{postfix}]",
            )
            self._bar.set_postfix_str(self.postfix(), refresh=True)

    def postfix(self) -> str:
        elapsed = max(time.monotonic() - self._start, 1e-9)
        rate = self.trees / elapsed
        parts = [f"{rate:.1f} trees/s"]
        if self.bytes_done:
            eta = elapsed * (self.total_bytes - self.bytes_done) / self.bytes_done
            parts.append(f"ETA {int(eta // 60)}:{int(eta % 60):02d}")
        if self.failed:
            parts.append(f"{self.failed} failed")
        return ", ".join(parts)

    def done(self, outcome: DriveOutcome, size_bytes: int) -> None:
        if outcome.ok:
            self.bytes_done += size_bytes
        else:  # a failed drive took little time: it says nothing of the rest's pace
            self.total_bytes = max(self.total_bytes - size_bytes, 1)
        self.trees += outcome.trees
        self.failed += not outcome.ok
        if self._bar is not None:
            self._bar.set_postfix_str(self.postfix(), refresh=False)
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
