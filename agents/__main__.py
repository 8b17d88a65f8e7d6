"""``python -m agents`` is ``python -m agents.train``."""

from __future__ import annotations

import sys

from agents.train import main

if __name__ == "__main__":
    sys.exit(main())
