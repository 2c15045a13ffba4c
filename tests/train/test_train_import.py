"""``import kitti_prep.train`` without torch: one KittiPrepError that says how to install it."""

import subprocess
import sys
import textwrap

import pytest

from kitti_prep.commands import import_torch
from kitti_prep.errors import TorchMissingError
from kitti_prep.train import INSTALL_HINT

_IMPORT = """
import sys
{block}
from kitti_prep.errors import KittiPrepError
try:
    import kitti_prep.train
except KittiPrepError as exc:
    assert isinstance(exc, ModuleNotFoundError) and exc.name == "torch", repr(exc)
    print(type(exc).__name__, exc)
except ModuleNotFoundError as exc:
    print("plain", exc.name)
else:
    print("imported")
"""

# torch importable but broken inside: a finder that fails to load it for another module's sake
_BROKEN = """
import importlib.abc, importlib.util
class _Broken(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, name, path=None, target=None):
        return importlib.util.spec_from_loader(name, self) if name == "torch" else None
    def create_module(self, spec):
        raise ModuleNotFoundError("No module named 'libtorch_fake'", name="libtorch_fake")
    def exec_module(self, module):
        pass
sys.meta_path.insert(0, _Broken())
"""


def _import_train(block: str) -> str:
    code = textwrap.dedent(_IMPORT).format(block=block)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def test_import_without_torch_raises_kitti_prep_error_with_install_hint():
    out = _import_train('sys.modules["torch"] = None  # import torch now fails: not found')
    assert out.startswith("TorchMissingError kitti_prep.train needs torch")
    assert out.endswith("install it with pip install 'kitti-prep[train]'")


def test_import_with_a_broken_torch_keeps_its_own_error():
    assert _import_train(_BROKEN) == "plain libtorch_fake"


def test_install_hint_is_the_one_the_cli_gives(monkeypatch):
    monkeypatch.setitem(sys.modules, "torch", None)
    with pytest.raises(TorchMissingError) as info:
        import_torch("train")
    assert str(info.value).endswith(INSTALL_HINT) and info.value.name == "torch"
