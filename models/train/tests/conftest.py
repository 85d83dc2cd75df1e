import sys
from pathlib import Path

# Tests run from the repository root: make `halo_train` and the test helpers
# importable without installing the package.
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import torch  # noqa: E402

# The CI machine is shared: one thread keeps the suite polite and deterministic.
torch.set_num_threads(1)
