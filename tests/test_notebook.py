"""The notebooks run end to end on the CPU at tiny sizes (DHAL_NOTEBOOK_FAST=1).

The quickstart plays the shipped policy and trains a 4-iteration smoke run; the Colab
notebook (its install, Drive, TensorBoard and download steps skip outside Colab) then
resumes a copy of that run to 6 iterations, evaluates and plays it. Both train at
tests/test_kill.py's shape (4 envs x 4 steps, 2-iteration chunks) and share the compile
cache (conftest), so their training chunk is loaded rather than compiled.
"""

import json
import os
import shutil
from pathlib import Path

import nbformat
import pytest

from dhal_jax.io import notebook_run

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
PLAY_FILES = ("rollout.mcap", "rollout.mp4", "fig9_modes.png", "fig6_prediction.png", "fig10_tsne.png",
              "latent_tsne.png")


def execute(name: str, **env) -> nbformat.NotebookNode:
    """Run notebook ``name`` in a fresh kernel at tiny sizes, with ``env`` added to its environment."""
    return notebook_run.execute(NOTEBOOKS / name, dict(
        DHAL_NOTEBOOK_FAST="1", JAX_PLATFORMS="cpu",
        PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])), **env), timeout_s=900)


def outputs(nb) -> list:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]


def text(nb) -> str:
    """Everything the notebook printed, and the plain-text form of what it displayed."""
    return "\n".join(o.get("text", "") + o.get("data", {}).get("text/plain", "") for o in outputs(nb))


def iterations(run: Path) -> list:
    return [json.loads(line)["iteration"] for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_notebooks_are_valid():
    for name in ("quickstart.ipynb", "colab_gpu.ipynb"):
        nb = nbformat.read(NOTEBOOKS / name, as_version=4)
        nbformat.validate(nb)
        assert not any(c.get("outputs") or c.get("execution_count") for c in nb.cells if c.cell_type == "code")
        stored = json.loads((NOTEBOOKS / name).read_text())
        assert all("id" in c for c in stored["cells"]), f"{name}: a cell without an id (nbformat 4.5)"
        tagged = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
        assert len(tagged) == 1, f"{name}: one cell tagged 'parameters'"


def test_live_training_view_follows_the_trainer(tmp_path, capsys):
    # Outside IPython the display handles print; the hook is what loop.run calls per chunk.
    from dhal_jax.io.notebook import BAR_WIDTH, LiveTraining

    live = LiveTraining(tmp_path, total=4, plot_every_s=0.0, tail=2)
    assert not (tmp_path / "training_curves.png").exists()      # no records yet: no curves
    live.write("compiling a 2-iteration chunk ...\n")
    live.write("compiled in 1.0 s\nit 2/4 | 8 steps")           # the last line still open
    live.write(" | ETA 0m01s\n")
    assert live.lines == ["compiled in 1.0 s", "it 2/4 | 8 steps | ETA 0m01s"]
    records = [{"iteration": i, "env_steps": 4 * (i + 1), "reward/glide": 0.1 * i, "reward/push": 0.2,
                "reward/sim2real": -0.1} for i in range(2)]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    live(2, records)
    assert (tmp_path / "training_curves.png").stat().st_size > 0
    assert repr(live).splitlines()[0] == f"[{'#' * (BAR_WIDTH // 2)}{'.' * (BAR_WIDTH // 2)}] 2/4 iterations"
    assert '<progress value="0.5000" max="1"' in live._repr_html_()
    assert "it 2/4 | 8 steps | ETA 0m01s" in capsys.readouterr().out


@pytest.fixture(scope="module")
def quickstart(tmp_path_factory):
    out = tmp_path_factory.mktemp("quickstart")
    return execute("quickstart.ipynb", DHAL_NOTEBOOK_OUT=out), out


def test_quickstart_plays_the_shipped_policy_and_trains(quickstart):
    nb, out = quickstart
    for name in PLAY_FILES:
        assert (out / "shipped" / name).stat().st_size > 0
    run = out / "run"
    assert iterations(run) == [0, 1, 2, 3]
    assert (run / "training_curves.png").stat().st_size > 0 and (run / "checkpoints").is_dir()
    kinds = {k for o in outputs(nb) for k in o.get("data", {})}
    assert {"image/png", "text/html"} <= kinds            # the figures, the video and the live view
    printed = text(nb)
    assert '"success_rate"' in printed
    assert "[" + "#" * 30 + "] 4/4 iterations" in printed   # the live bar, updated in place to the end
    assert "compiling a 2-iteration chunk" in printed       # the trainer's lines under the bar
    shown = notebook_run.figures(nb)                        # what `notebook_run --out` writes
    assert len(shown) >= 4 and all(png.startswith(b"\x89PNG") for png in shown.values())
    curves = nb.cells[int(max(shown)[4:6])]                   # the last figure: the training curves
    assert "plot_training_curves" in "".join(curves.source)


def test_notebook_run_refuses_bad_input(tmp_path, capsys):
    assert notebook_run.main([str(tmp_path / "missing.ipynb"), "--out", str(tmp_path / "o")]) == 2
    (tmp_path / "file").write_text("")
    assert notebook_run.main([str(NOTEBOOKS / "quickstart.ipynb"), "--out", str(tmp_path / "file")]) == 2
    assert notebook_run.main([str(NOTEBOOKS / "quickstart.ipynb")]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 3 and all(line.startswith("error: ") for line in lines), lines


def test_colab_notebook_resumes_evaluates_and_plays(quickstart, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(quickstart[1] / "run", run)
    nb = execute("colab_gpu.ipynb", DHAL_NOTEBOOK_RUN=run)
    printed = text(nb)
    assert "not on Colab" in printed and f"resuming {run}" in printed
    assert iterations(run) == list(range(6))
    results = json.loads((run / "eval.json").read_text())
    assert set(results) == {"ceramic"} and results["ceramic"]["episodes"] == 1
    for name in PLAY_FILES:
        assert (run / "play" / name).stat().st_size > 0
    kinds = {k for o in outputs(nb) for k in o.get("data", {})}
    assert {"image/png", "text/html", "text/markdown"} <= kinds   # figures, video, eval table
    assert "6/6 iterations" in printed
