"""The suite's seed: every generator in the tests derives from it (set RIPCLI_TEST_SEED to change)."""

import os

SEED = int(os.environ.get("RIPCLI_TEST_SEED", "20261212"))
