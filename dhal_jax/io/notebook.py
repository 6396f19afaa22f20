"""Notebook views: a training run followed live, and a rollout video inline.

``LiveTraining(run_dir, total)`` serves ``dhal_jax.training.loop.run`` as both its ``stream``
and its ``on_chunk`` hook: a progress bar with the trainer's latest lines under it (progress
line with env steps/s, reward per group and ETA; compile messages), and the run's
reward-group curves (glide, push, sim2real: the multi-critic's groups, paper Sec. III-C and
Table II) redrawn from ``metrics.jsonl`` after a chunk. Both are IPython display handles
updated in place: plain HTML, no widgets, so they work in Jupyter, Colab and nbclient alike
(outside IPython each update prints the plain-text bar).
``show_video`` embeds an mp4 (``rollout.mp4`` of ``dhal_jax.play``) with mediapy.
IPython and mediapy are imported on use (the ``notebooks`` extra).
"""

import html
import math
import time
import warnings
from pathlib import Path

from dhal_jax.io.plots import plot_training_curves

BAR_WIDTH = 30      # characters of the plain-text bar


class LiveTraining:
    """Progress bar + the trainer's last ``tail`` lines, and the reward-group curves (redrawn
    at most every ``plot_every_s`` seconds, and on ``close``). A context manager: leaving it
    draws the final curves, also after an interrupt."""

    def __init__(self, run_dir, total: int, plot_every_s: float = 10.0, tail: int = 6):
        from IPython.display import HTML, DisplayHandle

        self.run_dir = Path(run_dir)
        self.total = int(total)
        self.iteration = 0
        self.plot_every_s = plot_every_s
        self.tail = tail
        self.lines = []
        self._partial = ""
        self._plotted_at = -math.inf
        self._status, self._curves = DisplayHandle(), DisplayHandle()
        self._status.display(self)
        self._curves.display(HTML(""))
        self.plot()         # a resumed run's curves so far

    # the stream of MetricsLogger: whole lines land in the status under the bar
    def write(self, text: str) -> int:
        self._partial += text
        *done, self._partial = self._partial.split("\n")
        self.lines = (self.lines + [line.strip("\r") for line in done if line.strip()])[-self.tail:]
        return len(text)

    def flush(self) -> None:
        self._status.update(self)

    def __call__(self, iteration: int, records: list) -> None:
        """The ``on_chunk`` hook: move the bar, redraw the curves when due."""
        self.iteration = int(iteration)
        self._status.update(self)
        if time.monotonic() - self._plotted_at >= self.plot_every_s or self.iteration >= self.total:
            self.plot()

    def plot(self) -> None:
        """Redraw the curves (``run_dir/training_curves.png``) if the run has records yet."""
        from IPython.display import Image

        metrics = self.run_dir / "metrics.jsonl"
        if not (metrics.is_file() and metrics.stat().st_size):
            return
        path = plot_training_curves(self.run_dir / "training_curves.png", metrics)
        self._curves.update(Image(filename=str(path)))
        self._plotted_at = time.monotonic()

    def close(self) -> None:
        self.plot()
        self._status.update(self)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _fraction(self) -> float:
        return min(self.iteration / self.total, 1.0) if self.total else 1.0

    def __repr__(self) -> str:
        filled = round(self._fraction() * BAR_WIDTH)
        bar = f"[{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {self.iteration}/{self.total} iterations"
        return "\n".join([bar] + self.lines)

    def _repr_html_(self) -> str:
        lines = html.escape("\n".join(self.lines))
        return (f'<progress value="{self._fraction():.4f}" max="1" style="width:60%"></progress> '
                f"<b>{self.iteration}/{self.total}</b> iterations"
                f'<pre style="margin:4px 0">{lines}</pre>')


def show_video(path, width: int = 480) -> None:
    """Show the mp4 at ``path`` inline, ``width`` pixels wide: its H.264 stream embedded as it
    is (mediapy's HTML video tag; no re-encode)."""
    import imageio.v2 as imageio
    import mediapy
    from IPython.display import HTML, display

    with warnings.catch_warnings():     # ffmpeg's probe only execs after the fork (io/video.py)
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
        with imageio.get_reader(path) as reader:
            w, h = reader.get_meta_data()["size"]
    display(HTML(mediapy.html_from_compressed_video(Path(path).read_bytes(), width, round(h * width / w))))
