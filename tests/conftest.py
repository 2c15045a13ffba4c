"""Shared fixtures: the real KITTI samples (``$KITTI_PREP_TEST_DATA``, default ../shared/data
beside the checkout: tests/sample_data.py), synthetic builds, the benchmark scripts."""

import importlib.util
from pathlib import Path

import pytest

from tests.sample_data import missing_line, required, sample_data_dir

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = sample_data_dir()

EXTRAS = {
    "train": ("torch",),
    "maskrcnn": ("torch", "torchvision"),
    "dask": ("dask.distributed",),
    "blosc": ("hdf5plugin",),
    "plot": ("matplotlib",),
}
"""Optional extras of pyproject.toml: the marker of each (registered there) and the modules it
installs. A test marked ``@pytest.mark.<extra>`` is skipped, naming the extra, where they are
missing; every other test runs without any extra."""


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:  # the parent package is missing
        return False


def pytest_runtest_setup(item):
    for extra, modules in EXTRAS.items():
        if item.get_closest_marker(extra) is not None:
            missing = [m for m in modules if not _installed(m)]
            if missing:
                pytest.skip(f"needs the [{extra}] extra ({', '.join(missing)} not installed): "
                            f"pip install 'kitti-prep[{extra}]'")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of the real KITTI samples; a test that needs them is skipped with one line naming
    ``KITTI_PREP_TEST_DATA`` where they are missing, and fails instead under
    ``KITTI_PREP_REQUIRE_TEST_DATA=1`` (CI)."""
    if not SHARED_DATA.is_dir():
        (pytest.fail if required() else pytest.skip)(missing_line(SHARED_DATA))
    return SHARED_DATA


@pytest.fixture(scope="session")
def build96(tmp_path_factory):
    """Two synthetic scene flow 2015 scenes with clean masks, built at their native 96x320, so
    every ground-truth pixel lines up with an image pixel (adapters, export and plot tests)."""
    from kitti_prep.build.builder import build
    from kitti_prep.stages.pipeline_config import load_pipeline
    from kitti_prep.synth import generate

    root = tmp_path_factory.mktemp("synth96")
    generate("flow2015", root, sequences=2, frames=3, size=(96, 320), sensor_noise=False)
    out = tmp_path_factory.mktemp("shards96")
    config = load_pipeline("flow2015").with_stage_params("resize", size=[96, 320])
    build(config, root, out, masks=root / "masks_clean.json", progress=False)
    return out


@pytest.fixture()
def load_bench():
    """``load_bench(name)``: a fresh module of ``tests/bench/NAME.py`` (a folder the suite does
    not collect), loaded from its file."""

    def load(name: str):
        spec = importlib.util.spec_from_file_location(f"{name}_under_test",
                                                      REPO / "tests" / "bench" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load
