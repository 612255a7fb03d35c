"""QR matrices come from segno with the format's rules: exact ECC, no Micro
QR, smallest version unless given, the most compact mode, UTF-8 bytes."""

import numpy as np
import pytest
import segno

from qr3d_slice.errors import QR3DError
from qr3d_slice.qrcode import modules, qr_code, qr_matrix, qr_mode, qr_version


def finder_at(m: np.ndarray, r: int, c: int) -> bool:
    """A 7x7 finder pattern with its top-left module at (r, c)."""
    f = m[r:r + 7, c:c + 7]
    ring = np.ones((7, 7), bool)
    ring[1:6, 1:6] = False
    ring[2:5, 2:5] = True
    return f.shape == (7, 7) and bool((f == ring).all())


@pytest.mark.parametrize("data, ecc, version", [
    ("HELLO", "M", None), ("https://example.com/p/0001", "L", None), ("0123456789", "H", 3),
])
def test_matrix_layout(data, ecc, version):
    m = qr_matrix(data, ecc, version)
    n = m.shape[0]
    v = qr_version(data, ecc, version)
    assert m.dtype == bool and m.shape == (n, n) and n == modules(v) == 17 + 4 * v
    # finder patterns top-left, top-right, bottom-left; none bottom-right
    assert finder_at(m, 0, 0) and finder_at(m, 0, n - 7) and finder_at(m, n - 7, 0)
    assert not finder_at(m, n - 7, n - 7)
    # the dark module sits at row 4V+9, column 8 (above the bottom-left finder's
    # right side); a transposed or mirrored matrix has it elsewhere
    assert m[4 * v + 9, 8]
    if version:
        assert v == version


def test_version_is_smallest_and_ecc_exact():
    data = "https://qr3d.example.org/p/wave-33x33?m=1.2mm&s=zortrax-m200"
    assert qr_version(data, "M") == 4
    # segno would boost the ECC level by default; the format forbids it
    assert qr_code("HI", "L").error == "L"
    assert segno.make("HI", error="L").error != "L"   # why boost_error=False matters
    assert qr_code("1", "M").version == 1 and not qr_code("1", "M").is_micro


def test_modes():
    assert qr_mode("0123456789") == "numeric"
    assert qr_mode("HELLO WORLD") == "alphanumeric"
    assert qr_mode("hello") == "byte"
    assert qr_mode("日本") == "byte"            # UTF-8 bytes, not Kanji mode


def test_overflow_names_qr_data():
    with pytest.raises(QR3DError) as ei:
        qr_matrix("x" * 30, "H", 1)
    assert ei.value.path == "qr.data"
    assert "version 1" in ei.value.message and "smallest version that holds it is 4" in ei.value.message
    with pytest.raises(QR3DError) as ei:
        qr_matrix("x" * 3000, "H")
    assert "any QR version" in ei.value.message and "the first 1273 would" in ei.value.message
    with pytest.raises(QR3DError):
        qr_matrix("", "M")
    with pytest.raises(QR3DError):
        qr_matrix("x", "Z")


def test_decodes_as_printed_on_paper():
    cv2 = pytest.importorskip("cv2")
    data = "https://example.com/p/0001"
    m = qr_matrix(data, "M")
    img = np.pad(~m, 4, constant_values=True).astype(np.uint8) * 255   # quiet zone, dark = 0
    img = np.kron(img, np.ones((8, 8), np.uint8))
    text, _, _ = cv2.QRCodeDetector().detectAndDecode(img)
    assert text == data
    # (OpenCV also reads mirrored codes, so orientation is pinned by the
    # dark module at row 4V+9, column 8 in test_matrix_layout instead)
