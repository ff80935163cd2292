"""Budgets of the examples: full by default, tiny when SB3_FRPO_EXAMPLE_TINY=1 (as the test suite runs them)."""

import os

TINY = os.environ.get("SB3_FRPO_EXAMPLE_TINY", "0") == "1"


def budget(full: int, tiny: int) -> int:
    return tiny if TINY else full
