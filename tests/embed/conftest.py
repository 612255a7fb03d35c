import sys
from pathlib import Path

# The embed tests reuse tests/test_bspline.py's example loader.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
