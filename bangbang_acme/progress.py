"""Terminal progress for a training run: env steps, learner steps, latest evaluation, rates, ETA.

On a terminal it is a tqdm bar redrawn in place; elsewhere (a log file, CI) one plain line every
`interval` seconds, so logs stay readable.
"""
from __future__ import annotations

import sys
import time


class Progress:

  def __init__(self, total: int, initial: int = 0, stream=None, interval: float = 10.0,
               bar: bool | None = None):
    self._stream = stream or sys.stderr
    self._total = total
    self._initial = self._steps = initial
    self._start = time.time()
    self._interval = interval
    self._last_line = self._start  # the first line after `interval`, when rates mean something
    self._learner_start = None
    use_bar = self._stream.isatty() if bar is None else bar
    self._bar = None
    if use_bar:
      from tqdm import tqdm
      self._bar = tqdm(total=total, initial=initial, unit="step", file=self._stream,
                       dynamic_ncols=True, mininterval=0.5, smoothing=0.05)

  def update(self, env_steps: int, learner_steps: int, eval_return: float):
    """Cheap to call every env step: it formats and draws only when a redraw is due."""
    if self._learner_start is None:
      self._learner_start = learner_steps
    now = time.time()
    if now - self._last_line < (0.5 if self._bar is not None else self._interval):
      return
    self._last_line = now
    elapsed = max(now - self._start, 1e-9)
    sgd_rate = (learner_steps - self._learner_start) / elapsed
    shown = "-" if eval_return != eval_return else f"{eval_return:.1f}"  # NaN: none yet
    status = f"learner steps {learner_steps} ({sgd_rate:.1f}/s) | eval return {shown}"
    if self._bar is not None:
      # Past the limit (actors finish their episodes) the bar stays full: a tqdm bar whose
      # count exceeds its total drops the total ("21000step").
      shown_steps = min(env_steps, self._total)
      self._bar.set_postfix_str(status, refresh=False)
      self._bar.update(shown_steps - self._steps)
      self._steps = shown_steps
      return
    rate = (env_steps - self._initial) / elapsed
    eta = max(0, self._total - env_steps) / max(rate, 1e-9)
    eta = f"{eta / 60:5.1f} min" if rate > 0 else "-"
    print(f"env steps {env_steps:>9}/{self._total} | {status} | {rate:6.0f} steps/s | "
          f"ETA {eta}", file=self._stream, flush=True)
    self._steps = env_steps

  def close(self):
    if self._bar is not None:
      self._bar.close()
