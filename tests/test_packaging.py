"""The distribution ships every package of the source tree (pyproject lists
them by hand, because the bundled profiles live in the top-level profiles/)."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_every_package_is_listed_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts)
             for top in ("qr3d_slice", "printer") for p in (ROOT / top).rglob("__init__.py")}
    assert found - listed == set(), f"packages missing from pyproject.toml: {sorted(found - listed)}"


def test_profiles_are_package_data():
    from importlib.resources import files
    names = [p.name for p in files("qr3d_slice.profiles").iterdir()]
    assert "zortrax-m200-abs.toml" in names
