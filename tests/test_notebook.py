"""The quickstart notebook runs end to end (tiny settings via DHAL_NOTEBOOK_FAST=1)."""

import json
import os
from pathlib import Path

import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"


def test_notebooks_are_valid():
    for name in ("quickstart.ipynb", "colab_gpu.ipynb"):
        nb = nbformat.read(NOTEBOOKS / name, as_version=4)
        nbformat.validate(nb)
        assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code")   # stored clean
        stored = json.loads((NOTEBOOKS / name).read_text())
        assert all("id" in c for c in stored["cells"]), f"{name}: a cell without an id (nbformat 4.5)"


def test_quickstart_executes(tmp_path, monkeypatch):
    run = tmp_path / "run"
    monkeypatch.setenv("DHAL_NOTEBOOK_FAST", "1")
    monkeypatch.setenv("DHAL_NOTEBOOK_RUN", str(run))
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    nb = nbformat.read(NOTEBOOKS / "quickstart.ipynb", as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3",
                   resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    for name in ("rollout.mcap", "rollout.mp4", "fig9_modes.png", "fig6_prediction.png", "fig10_tsne.png",
                 "latent_tsne.png"):
        assert (run / "play" / name).stat().st_size > 0
    assert (run / "training_curves.png").exists() and (run / "checkpoints").is_dir()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    kinds = {k for o in outputs for k in o.get("data", {})}
    assert {"image/png", "text/html"} <= kinds            # the figures and the embedded video
    assert any('"success_rate"' in o.get("text", "") for o in outputs)
