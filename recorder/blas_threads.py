"""One BLAS thread per process for the command line's commands, set before numpy loads.

numpy's and scipy's OpenBLAS each start a thread per core when they load, and those threads
spin-wait after a call. canopycorr's arrays are small (3 x 3 rotations applied to point clouds)
and its commands already run one process per core (a replay: the main process, the decoding
process and a tree worker on two cores), so the extra threads only take CPU from the other
processes: on a 120 s drive, one thread each saves about 0.45 core-seconds and 0.25-0.3 s of the
replay's wall time, with the same results (``benchmarks/README.md``). OpenBLAS reads the count
once, when it loads, so this must run before numpy is imported; child processes inherit it. A
count the user set is kept.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

#: The variable OpenBLAS (numpy's and scipy's wheels) reads at load for its thread count.
BLAS_THREADS_VARIABLE = "OPENBLAS_NUM_THREADS"


def one_blas_thread(environ: MutableMapping[str, str] = os.environ) -> None:
    """Ask for one OpenBLAS thread in this process and the ones it starts, unless the user chose."""
    environ.setdefault(BLAS_THREADS_VARIABLE, "1")


__all__ = ["BLAS_THREADS_VARIABLE", "one_blas_thread"]
