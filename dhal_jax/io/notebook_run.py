"""Run a notebook headless and keep its figures: ``nbclient`` executes it in a fresh kernel,
every PNG it displayed is written out, and so is the executed notebook.

    python -m dhal_jax.io.notebook_run notebooks/quickstart.ipynb --out quickstart_out
    python -m dhal_jax.io.notebook_run notebooks/quickstart.ipynb --out quickstart_out --fast

The notebooks read ``DHAL_NOTEBOOK_OUT`` (their output folder, here ``--out``) and
``DHAL_NOTEBOOK_FAST=1`` (tiny sizes, ``--fast``). Figures are named
``cell<NN>_<k>.png`` after the code cell (0-based among all cells) that displayed them; the
last display of an updated handle is the one kept (e.g. the live training curves at the end).
Needs the ``notebooks`` extra (nbclient, nbformat, ipykernel).
"""

import base64
import os
import sys
from pathlib import Path

from dhal_jax.config_utils import ConfigError, OneLineParser
from dhal_jax.io.files import check_writable, write_text_atomic


def execute(path, env: dict | None = None, timeout_s: int = 1800):
    """The notebook at ``path`` executed in a fresh ``python3`` kernel whose working directory
    is the notebook's folder and whose environment is this one plus ``env``."""
    import nbformat
    from nbclient import NotebookClient

    path = Path(path)
    nb = nbformat.read(path, as_version=4)
    kernel_env = dict(os.environ, **{k: str(v) for k, v in (env or {}).items()})
    NotebookClient(nb, timeout=timeout_s, kernel_name="python3",
                   resources={"metadata": {"path": str(path.parent.resolve())}}).execute(env=kernel_env)
    return nb


def figures(nb) -> dict:
    """``{file name: PNG bytes}`` of every image the executed notebook ``nb`` shows."""
    found = {}
    for index, cell in enumerate(nb.cells):
        images = [o["data"]["image/png"] for o in cell.get("outputs", []) if "image/png" in o.get("data", {})]
        for k, data in enumerate(images):
            found[f"cell{index:02d}_{k}.png"] = base64.b64decode(data)
    return found


def parse_args(argv):
    p = OneLineParser(prog="python -m dhal_jax.io.notebook_run", description=__doc__.split("\n\n")[0])
    p.add_argument("notebook", help="the .ipynb to run")
    p.add_argument("--out", required=True, help="folder for the notebook's outputs, figures and executed copy")
    p.add_argument("--fast", action="store_true", help="tiny sizes (DHAL_NOTEBOOK_FAST=1), as CI runs them")
    args = p.parse_args(argv)
    if not Path(args.notebook).is_file() or Path(args.notebook).suffix != ".ipynb":
        raise ConfigError(f"{args.notebook} is not a notebook file (.ipynb)")
    args.out = Path(args.out)
    check_writable(args.out, folder=True)
    return args


def main(argv=None) -> int:
    try:
        args = parse_args(argv)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    import nbformat

    args.out.mkdir(parents=True, exist_ok=True)
    env = {"DHAL_NOTEBOOK_OUT": args.out.resolve(), **({"DHAL_NOTEBOOK_FAST": "1"} if args.fast else {})}
    nb = execute(args.notebook, env)
    write_text_atomic(args.out / Path(args.notebook).name, nbformat.writes(nb))
    for name, data in figures(nb).items():
        (args.out / name).write_bytes(data)
        print(args.out / name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
