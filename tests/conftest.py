"""Shared fixtures."""

from __future__ import annotations

import pytest

from sshc.estimation.defaults import default_params
from sshc.estimation.model import SSHCParams
from sshc.synergy.linear import paper_synergy
from synthetic_maps import TanhSynergy


@pytest.fixture
def paper_params() -> SSHCParams:
    return default_params(paper_synergy(), feedback_variance=0.3)


@pytest.fixture
def tanh_synergy() -> TanhSynergy:
    return TanhSynergy(5, 2, seed=3)
