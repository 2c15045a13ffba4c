"""Batches shipped from DataLoader workers through reused shared regions arrive as collated."""

import subprocess
import sys

import pytest

torch = pytest.importorskip("torch", reason="needs the [train] extra: pip install 'kitti-prep[train]'")
import torch.multiprocessing  # noqa: E402,F401  (registers the shared-memory reducers)
from multiprocessing.reduction import ForkingPickler  # noqa: E402
from torch.utils.data import DataLoader, Dataset, default_collate  # noqa: E402

from kitti_prep.train import transport  # noqa: E402
from kitti_prep.train.transport import SLOT_KEY, ship, ship_batch  # noqa: E402

BULK = ["image", "depth", "labels"]


def _sample(i: int) -> dict:
    g = torch.Generator().manual_seed(i)
    return {"image": torch.randint(0, 256, (3, 5, 7), dtype=torch.uint8, generator=g),
            "index": torch.tensor(i),
            "depth": torch.rand((1, 4, 6), generator=g),
            "labels": torch.randint(0, 9, (2, 5, 7), dtype=torch.uint8, generator=g)}


def _expected(samples: list[dict]) -> dict:
    batch = default_collate(samples)
    batch["image"] = batch["image"].float().div_(255.0)
    return batch


def _batch(owner, indices):
    return default_collate(ship_batch(owner, [_sample(i) for i in indices], BULK, to_float=["image"]))


def _ship(owner, i):
    return ship(owner, _sample(i), BULK, to_float=["image"])


def _arrived(batch):
    return ForkingPickler.loads(ForkingPickler.dumps(batch))


def _busy(owner) -> list[int]:
    return [int(region[0]) for region in owner._kp_worker_slots.regions]


def _assert_same(got: dict, expected: dict):
    assert type(got) is dict and list(got) == list(expected)
    for key, value in expected.items():
        assert got[key].dtype == value.dtype and got[key].shape == value.shape, key
        assert got[key].is_contiguous(), key
        assert torch.equal(got[key], value), key


class Owner:
    pass


def test_a_batch_arrives_as_the_collated_samples_with_floats_as_views_of_its_region():
    owner = Owner()
    batch = _batch(owner, [0, 1, 2])
    assert set(batch) == {"index", SLOT_KEY}
    assert batch[SLOT_KEY] == ["0:0", "0:1", "0:2"]  # strings: the batch holds no tensor of its own
    got = _arrived(batch)
    _assert_same(got, _expected([_sample(i) for i in range(3)]))
    region = owner._kp_worker_slots.regions[0]
    lo, hi = region.data_ptr(), region.data_ptr() + region.numel()
    assert all(lo <= got[k].data_ptr() < hi for k in BULK)  # nothing copied in the main process
    assert _busy(owner) == [1]
    del got
    assert _busy(owner) == [0]  # no view left: the worker may reuse it


def test_a_view_of_one_tensor_keeps_the_region_busy():
    owner = Owner()
    row = _arrived(_batch(owner, [0, 1]))["image"][1]
    assert _busy(owner) == [1]
    assert torch.equal(row, _sample(1)["image"].float() / 255.0)
    del row
    assert _busy(owner) == [0]


def test_an_unbatched_sample_arrives_without_a_batch_dimension():
    got = _arrived(_ship(Owner(), 4))
    expected = _sample(4)
    expected["image"] = expected["image"].float() / 255.0
    _assert_same(got, expected)


def test_samples_shipped_one_by_one_arrive_copied_and_free_their_regions_at_once():
    owner = Owner()
    batch = default_collate([_ship(owner, i) for i in range(3)])
    assert batch[SLOT_KEY] == ["0:0", "1:0", "2:0"]
    got = _arrived(batch)
    _assert_same(got, _expected([_sample(i) for i in range(3)]))
    assert _busy(owner) == [0, 0, 0]


def test_busy_regions_are_not_reused_and_a_smaller_batch_takes_a_free_larger_region():
    owner = Owner()
    first, second = _batch(owner, [0, 1, 2]), _batch(owner, [3, 4, 5])  # neither arrived yet
    assert [first[SLOT_KEY][0], second[SLOT_KEY][0]] == ["0:0", "1:0"]
    held = _arrived(first)
    _assert_same(_arrived(second), _expected([_sample(i) for i in (3, 4, 5)]))
    last = _batch(owner, [6, 7])  # region 0 is held, region 1 is free again
    assert last[SLOT_KEY] == ["1:0", "1:1"] and len(owner._kp_worker_slots.regions) == 2
    _assert_same(_arrived(last), _expected([_sample(6), _sample(7)]))
    _assert_same(held, _expected([_sample(i) for i in (0, 1, 2)]))  # untouched by the others


def test_a_sample_of_another_shape_is_refused_with_a_message():
    owner = Owner()
    _ship(owner, 0)
    odd = _sample(1)
    odd["image"] = odd["image"][:, :4]
    with pytest.raises(ValueError, match="must share keys, shapes and dtypes"):
        ship(owner, odd, BULK, to_float=["image"])


def test_a_to_float_key_that_is_not_uint8_is_refused_with_a_message():
    with pytest.raises(ValueError, match="to_float key 'depth' is torch.float32, not torch.uint8"):
        ship(Owner(), _sample(0), BULK, to_float=["depth"])


def test_an_empty_batch_is_refused_with_a_message():
    with pytest.raises(ValueError, match="needs at least one sample"):
        ship_batch(Owner(), [], BULK)


def test_regions_of_exited_workers_are_forgotten():
    done = subprocess.Popen([sys.executable, "-c", "pass"])
    done.wait()  # exited and reaped: its pid names no process
    transport._keep_mapped((done.pid, 1), {})
    assert (done.pid, 1) in transport._received
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        transport._keep_mapped((live.pid, 1), {})
        assert (done.pid, 1) not in transport._received and (live.pid, 1) in transport._received
    finally:
        live.kill()
        live.wait()
        transport._received.pop((live.pid, 1), None)


def test_a_region_travels_with_its_first_batch_only():
    owner = Owner()
    first = _batch(owner, [0, 1])
    assert list(first.__reduce__()[1][2]) == [0]  # the region itself, with the first batch
    del first
    _arrived(_batch(owner, [4, 5]))  # region 1 (region 0 never arrived, so stays busy)
    second = _batch(owner, [2, 3])  # region 1 again, freed on arrival of the last
    assert second[SLOT_KEY] == ["1:0", "1:1"] and second.__reduce__()[1][2] == {}  # by number
    _assert_same(_arrived(second), _expected([_sample(2), _sample(3)]))


def test_two_datasets_shipping_from_one_process_keep_their_regions_apart():
    a, b = Owner(), Owner()
    got_a, got_b = _arrived(_batch(a, [0, 1])), _arrived(_batch(b, [2, 3]))  # both region 0
    _assert_same(got_a, _expected([_sample(0), _sample(1)]))
    _assert_same(got_b, _expected([_sample(2), _sample(3)]))


class Shipping(Dataset):
    def __len__(self):
        return 40

    def _make(self, i):
        s = _sample(i)
        if torch.utils.data.get_worker_info() is None:
            s["image"] = s["image"].float() / 255.0
        return s

    def __getitem__(self, i):
        if torch.utils.data.get_worker_info() is None:
            return self._make(i)
        return _ship(self, i)

    def __getitems__(self, indices):
        if torch.utils.data.get_worker_info() is None:
            return [self._make(i) for i in indices]
        return ship_batch(self, [_sample(i) for i in indices], BULK, to_float=["image"])


@pytest.mark.parametrize("batch_size", [4, None])
def test_two_workers_deliver_what_the_main_process_makes(batch_size):
    kept = []  # held batches keep their regions: the next ones take others
    for got, expected in zip(DataLoader(Shipping(), batch_size=batch_size, num_workers=2),
                             DataLoader(Shipping(), batch_size=batch_size), strict=True):
        _assert_same(got, expected)
        kept = (kept + [(got, expected)])[-3:]
    for got, expected in kept:  # still what they were when they arrived
        _assert_same(got, expected)


def test_two_workers_deliver_with_the_file_system_sharing_strategy_too():
    before = torch.multiprocessing.get_sharing_strategy()
    torch.multiprocessing.set_sharing_strategy("file_system")
    try:
        for got, expected in zip(DataLoader(Shipping(), batch_size=4, num_workers=2),
                                 DataLoader(Shipping(), batch_size=4), strict=True):
            _assert_same(got, expected)
    finally:
        torch.multiprocessing.set_sharing_strategy(before)


def test_two_spawned_workers_deliver_what_the_main_process_makes():
    loader = DataLoader(Shipping(), batch_size=4, num_workers=2, multiprocessing_context="spawn")
    for got, expected in zip(loader, DataLoader(Shipping(), batch_size=4), strict=True):
        _assert_same(got, expected)
