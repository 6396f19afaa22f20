"""Files that ship with the package: the MJCF models and the default policy.

An installed wheel holds them as package data (``dhal_jax/mjcf``, ``dhal_jax/assets``), found
through ``importlib.resources``. A source checkout keeps the MJCF in ``mjcf/`` beside the
package, used when the checkout is imported straight from ``PYTHONPATH`` or installed with
``pip install -e``.
"""

from importlib import resources
from pathlib import Path

#: The source checkout's MJCF folder (``mjcf/`` at the repository root).
SOURCE_MJCF_DIR = Path(__file__).resolve().parent.parent / "mjcf"


def package_path(*parts: str) -> Path:
    """``dhal_jax/<parts>`` as a file system path (an installed or a source package)."""
    return Path(str(resources.files("dhal_jax").joinpath(*parts)))


def mjcf_dir() -> Path:
    """The folder of the MJCF models: the package's ``mjcf/``, else the checkout's."""
    packaged = package_path("mjcf")
    if packaged.is_dir():
        return packaged
    if SOURCE_MJCF_DIR.is_dir():
        return SOURCE_MJCF_DIR
    raise FileNotFoundError(f"no MJCF folder: neither {packaged} nor {SOURCE_MJCF_DIR} exists")


def mjcf_path(name: str) -> Path:
    """One MJCF (or asset) file, e.g. ``mjcf_path("scene_flat.xml")``."""
    return mjcf_dir() / name


def shipped_policy_dir() -> Path:
    """The default policy's checkpoint folder (``dhal_jax/assets/policy``)."""
    return package_path("assets", "policy")
