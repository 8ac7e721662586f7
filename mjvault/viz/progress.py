"""Progress of long work on the terminal: one line updated in place, or plain lines.

On a terminal the line is a tqdm bar (what is done of the whole, the elapsed time and
the estimated time left, and a short status); when the output is not a terminal (a
log file, CI) the same status is printed as plain lines, at most one every
`PLAIN_INTERVAL_S`, and whenever the status says something new (a new phase).
"""

from __future__ import annotations

import math
import sys
import time

PLAIN_INTERVAL_S = 5.0


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = max(0, round(seconds))
    minutes, s = divmod(seconds, 60)
    return f"{minutes} min {s:02d} s" if minutes else f"{s} s"


class Progress:
    """Progress over `total` units of work (e.g. vaults), shown on `stream`.

    update(done, status): `done` units so far (absolute), `status` a short text; the
    estimate of the time left is the whole's, at the rate so far, and unknown ("?") once
    the work done reaches the total before close() (the work outran its plan: a solver
    past its planned iterations). close() ends it.
    """

    def __init__(self, total: float, *, label: str = "", stream=None, interval_s=PLAIN_INTERVAL_S,
                 terminal: bool | None = None):
        self.stream = sys.stderr if stream is None else stream
        self.total = max(float(total), 1.0)
        self.label = label
        self.interval_s = interval_s
        self.start = time.perf_counter()
        self._last_print = -math.inf
        self._last_kind = None
        is_tty = getattr(self.stream, "isatty", lambda: False)()
        self.terminal = is_tty if terminal is None else terminal
        self._bar = None
        self._status = ""
        if self.terminal:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=label, file=self.stream, leave=True,
                             dynamic_ncols=True, unit="vault", unit_scale=False,
                             bar_format="{desc} {percentage:3.0f}%|{bar}| {elapsed}<{remaining} "
                                        "{postfix}")

    def eta_s(self, done: float) -> float:
        elapsed = time.perf_counter() - self.start
        if done <= 0 or done >= self.total:
            return math.inf
        return elapsed * max(self.total - done, 0.0) / done

    def update(self, done: float, status: str = "", *, kind: str | None = None):
        """`kind` (e.g. the phase): a new kind is always printed on plain output."""
        done = min(float(done), self.total)
        if self._bar is not None:
            self._bar.total = self.total
            self._bar.n = done
            self._status = status
            if done >= self.total:  # tqdm would show no time left
                status = f"{status} | past the plan, time left unknown"
            self._bar.set_postfix_str(status, refresh=False)
            self._bar.refresh()
            return
        now = time.perf_counter()
        if kind == self._last_kind and now - self._last_print < self.interval_s:
            return
        self._last_print, self._last_kind = now, kind
        percent = 100.0 * done / self.total
        print(f"{self.label} {percent:3.0f}% | {status} | elapsed "
              f"{_duration(now - self.start)}, ETA {_duration(self.eta_s(done))}",
              file=self.stream, flush=True)

    def close(self, status: str = ""):
        if self._bar is not None:
            self._bar.n = self.total
            # (the last status as given: a run that ends on its plan is not past it)
            self._bar.set_postfix_str(status or self._status, refresh=False)
            self._bar.close()
        elif status:
            print(f"{self.label} done | {status} | {_duration(time.perf_counter() - self.start)}",
                  file=self.stream, flush=True)
