"""The loader benchmarks' epoch timer (tests/bench/loader_timing.py) on a trivial dataset."""

import pytest

torch = pytest.importorskip("torch", reason="needs the [train] extra: pip install 'kitti-prep[train]'")


class Squares(torch.utils.data.Dataset):
    def __len__(self):
        return 10

    def __getitem__(self, i):
        x = torch.full((256, 256), float(i))
        for _ in range(40):  # ~10 ms of CPU per item: well above /proc's 10 ms tick over the window
            x = x @ x.T / 256.0
        return {"x": x}


@pytest.mark.parametrize("workers", [0, 2])
def test_an_epoch_counts_its_items_and_splits_cpu_between_the_processes(load_bench, workers):
    timing = load_bench("loader_timing")
    got = timing.epoch(Squares(), workers, samples=48, batch=4, count=lambda b: len(b["x"]))
    assert set(got) == {"samples_per_s", "cpu_ms_per_item", "main_cpu_ms_per_item",
                        "main_sys_ms_per_item", "workers_cpu_ms_per_item", "workers_sys_ms_per_item",
                        "steady_cpu_ms_per_item", "steady_main_cpu_ms_per_item",
                        "steady_workers_cpu_ms_per_item"}
    assert got["samples_per_s"] > 0 and got["cpu_ms_per_item"] > 0
    assert got["cpu_ms_per_item"] == pytest.approx(got["main_cpu_ms_per_item"]
                                                   + got["workers_cpu_ms_per_item"])
    assert got["steady_cpu_ms_per_item"] == pytest.approx(got["steady_main_cpu_ms_per_item"]
                                                          + got["steady_workers_cpu_ms_per_item"])
    if workers:
        assert got["workers_cpu_ms_per_item"] > 0 and got["steady_workers_cpu_ms_per_item"] > 0
    else:
        assert got["workers_cpu_ms_per_item"] == 0 and got["steady_workers_cpu_ms_per_item"] == 0
