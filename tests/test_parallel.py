"""Layers in parallel give what one process gives: the same regions, the
same toolpaths, the same G-code, in the same order."""

from __future__ import annotations

import os

import pytest
from support.batch_parts import small_doc

from qr3d_slice import parallel
from qr3d_slice.partfile import part_from_dict
from qr3d_slice.pipeline import embedded, slice_part


def _square(x):
    return x * x


def _scaled(shared, x):
    return shared["k"] * x + os.getpid() * 0      # runs in a worker; the dict came by fork


def test_map_keeps_the_order_and_reaches_the_workers():
    items = list(range(40))
    assert parallel.map_in_order(_square, items, jobs=2) == [x * x for x in items]
    assert parallel.map_in_order(_scaled, items, shared={"k": 3}, jobs=2) == [3 * x for x in items]
    assert parallel.map_in_order(_square, [], jobs=2) == []


def _worker_pids(_):
    return os.getpid()


def test_the_work_runs_in_other_processes():
    pids = set(parallel.map_in_order(_worker_pids, list(range(16)), jobs=2))
    assert os.getpid() not in pids and 1 <= len(pids) <= 2


@pytest.fixture(scope="module")
def small():
    return embedded(part_from_dict(small_doc(), sets=["process.layer_height_mm=0.19", "process.infill_density=0.1"]))


def test_a_parallel_slice_is_the_serial_slice(small, monkeypatch):
    monkeypatch.setattr(parallel, "workers", lambda: 2)
    two = slice_part(small)
    monkeypatch.setattr(parallel, "workers", lambda: 1)
    one = slice_part(small)
    assert len(one.layers) == len(two.layers) > 20
    for a, b in zip(one.layers, two.layers):
        assert a.region.equals_exact(b.region, 0.0)
    assert one.gcode == two.gcode


def test_a_part_slices_with_one_blas_thread(monkeypatch):
    """OpenBLAS's sums depend on its thread count: the pipeline pins it to
    one thread, so a part slices to the same G-code on every machine (and in
    a batch's workers, which Dask starts with one)."""
    from threadpoolctl import threadpool_info, threadpool_limits

    import qr3d_slice.slicer.slicing as slicing
    from qr3d_slice.partfile import part_from_dict
    from qr3d_slice.pipeline import slice_part

    seen = []

    class Seen(Exception):
        pass

    def spy(*args, **kwargs):       # the slice's threads seen, the rest of the slice is not needed
        seen.append([i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"])
        raise Seen

    monkeypatch.setattr(slicing, "slice_solid", spy)
    part = part_from_dict(small_doc(), file="small.json", base_dir=None,
                          sets=["process.layer_height_mm=0.29", "process.raft=false"])
    with threadpool_limits(limits=2, user_api="blas"):
        with pytest.raises(Seen):
            slice_part(part)
        after = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    assert seen and all(n == 1 for n in seen[0])
    assert after and all(n <= 2 for n in after)        # given back as it was, also on an error
