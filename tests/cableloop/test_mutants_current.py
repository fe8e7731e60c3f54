"""`scripts/mutate_safety.py` stays runnable: each mutant's original text is in its file once
(a refactor that moves the code must move the mutant with it)."""

from __future__ import annotations

import importlib.util
import sys

import pytest

from tests.conftest import ROOT

spec = importlib.util.spec_from_file_location("mutate_safety", ROOT / "scripts" / "mutate_safety.py")
assert spec is not None and spec.loader is not None
mod = importlib.util.module_from_spec(spec)
sys.modules["mutate_safety"] = mod  # dataclasses look their module up
spec.loader.exec_module(mod)


@pytest.mark.parametrize("mutant", mod.MUTANTS, ids=lambda m: m.name)
def test_the_mutant_applies(mutant):
    assert (ROOT / mutant.path).read_text().count(mutant.old) == 1
    for t in mutant.tests:
        assert (ROOT / t.split("::")[0]).is_file(), t
