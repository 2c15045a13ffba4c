"""One module per ``kitti-prep`` sub-command; see :mod:`kitti_prep.cli`."""

import argparse


def add_quiet(parser: argparse.ArgumentParser) -> None:
    """Add the shared ``-q/--quiet`` flag (silences progress bars)."""
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bars")


def import_torch(command: str, threads: int | None = None):
    """Import torch for ``command`` (TorchMissingError saying how to install it if absent) and
    set its CPU thread count when ``threads`` is given."""
    from kitti_prep.errors import TORCH_INSTALL_HINT, TorchMissingError

    try:
        import torch
    except ImportError as exc:
        raise TorchMissingError(f"kitti-prep {command} needs torch; install it with "
                                f"{TORCH_INSTALL_HINT}", name="torch") from exc
    if threads:
        torch.set_num_threads(threads)
    return torch
