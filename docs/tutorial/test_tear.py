from pathlib import Path

from gmrules.engine import load_rules
from gmrules.testing import assert_conserves, check_rule

HERE = Path(__file__).parent


def test_tear_keeps_every_gmap_valid():
    symbols = load_rules(HERE / "tear.rules")
    check_rule("tear", symbols, dim=2)      # random G-maps: stays valid, batch == sequential


def test_tear_conserves_mass():
    assert_conserves(HERE / "tearing.rules", "tear", "mass", steps=5)   # 1e-12 relative
