"""Running sections: the timestamped log and captured output of other benchmarks."""

from __future__ import annotations

import contextlib
import io
import time


class Log:
    def __init__(self):
        self.t0 = time.perf_counter()

    def __call__(self, msg):
        print(f"[{time.perf_counter() - self.t0:7.1f} s] {msg}", flush=True)


def _capture(fn, *a):
    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        try:
            rc = fn(*a)
        except SystemExit as exc:
            rc = exc.code
        except Exception as exc:
            print(f"failed: {type(exc).__name__}: {exc}")
            rc = 1
    return buf.getvalue(), rc, time.perf_counter() - t0
