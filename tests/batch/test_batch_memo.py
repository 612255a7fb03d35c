"""What a batch's codes share (qr3d_slice.memo): each code's G-code is the
one a slice without the memo writes, byte for byte, while the placement,
the untouched patches' grids, the layers below the grooves and their runs
of toolpaths are computed once."""

import pytest

from qr3d_slice.batch.work import part_with_payload
from qr3d_slice.memo import MISSING, Memo, digest
from qr3d_slice.partfile import part_from_dict
from qr3d_slice.pipeline import slice_part
from support.batch_parts import FAST
from support.parts import tag_doc

PAYLOADS = ["SN-0001", "SN-0002"]


@pytest.fixture(scope="module")
def base():
    """The tag on a 12 mm slab: its grooves (3.6 mm deep) reach down to
    z = 2.5 mm of the 6 mm one, so it gets 6 mm more below them."""
    doc = tag_doc()
    doc["solid"]["base_z"] = -6.0
    # the profile's layers (the counts below are of them), coarse roads
    coarse = [s for s in FAST if not s.startswith("process.layer_height_mm=")]
    return part_from_dict(doc, file="tag.json", base_dir=None, sets=coarse)


@pytest.fixture(scope="module")
def runs(base):
    """Each payload sliced with the memo; the last also without it (the first
    only fills the memo: what it reuses, the later codes do)."""
    memo = Memo()
    out = []
    for p in PAYLOADS:
        part = part_with_payload(base, p)
        before = (dict(memo.hits), dict(memo.misses))
        shared = slice_part(part, memo=memo)
        alone = slice_part(part) if p == PAYLOADS[-1] else None
        out.append((p, shared, alone, before, (dict(memo.hits), dict(memo.misses))))
    return memo, out


def test_every_code_is_the_gcode_of_its_own_slice(runs):
    _, out = runs
    p, shared, alone, _, _ = out[-1]
    assert shared.gcode == alone.gcode, p
    assert len({shared.gcode for _, shared, _, _, _ in out}) == len(PAYLOADS)   # each code its own


def test_the_later_codes_reuse_what_the_grooves_do_not_reach(runs):
    memo, out = runs
    _, _, _, before, after = out[1]
    hits = {k: after[0].get(k, 0) - before[0].get(k, 0) for k in after[0]}
    misses = {k: after[1].get(k, 0) - before[1].get(k, 0) for k in after[1]}
    assert hits["placement"] == 1 and misses.get("placement", 0) == 0
    # the four patches around the code keep their grids; the grooved one is new
    assert hits["grid"] == 4 and misses["grid"] == 1
    # the slab's lower layers are the same: whole batches of planes (32
    # planes, a new batch at each patch's bottom) and runs of 24 layers
    assert hits["section"] >= 2 and misses["section"] >= 1
    assert hits["run"] == 2 and misses["run"] == 2


def test_digest_tells_apart_what_differs():
    import numpy as np
    a = np.arange(6.0)
    assert digest(a) == digest(a.copy())
    assert digest(a) != digest(a.reshape(2, 3))
    assert digest(a) != digest(a.astype(np.float32))
    assert digest((1, "x")) != digest((1, "y")) != digest([1, "x", None])
    assert digest(1) != digest(1.0) != digest(True)
    with pytest.raises(TypeError):
        digest(object())


def test_the_memo_keeps_what_is_used_and_drops_the_rest():
    m = Memo(max_entries=3)
    m.put("k", b"shared", 1)
    for i in range(10):            # every code looks the shared entry up, and adds its own
        assert m.get("k", b"shared") == 1
        m.put("k", bytes([i]), i)
    assert len(m) == 3 and m.get("k", b"shared") == 1
    assert m.get("k", bytes([0])) is MISSING and m.get("k", bytes([9])) == 9
    assert m.hits["k"] == 12 and m.misses["k"] == 1
