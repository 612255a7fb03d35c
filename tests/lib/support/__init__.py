"""What tests share: fixtures' building blocks, importable as ``support.x``
(pyproject puts tests/lib on pytest's pythonpath).  Tests import from here,
never from one another."""
