"""``python -m equigrasp.cli`` (what ``torchrun -m equigrasp.cli train ...`` runs)."""

import sys

from equigrasp.cli import main

sys.exit(main())
