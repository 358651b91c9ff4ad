"""docs/skeleton-format.md's joint table must match pccodec.motion.skeleton_model."""
from __future__ import annotations

import re

from pccodec.datasets import REPO_ROOT
from pccodec.motion.skeleton_model import BETA, COMPONENTS, JOINT_NAMES, PARENTS


def test_joint_table_matches_the_model():
    text = (REPO_ROOT / "docs" / "skeleton-format.md").read_text()
    rows = re.findall(r"^\| (\d+) \| (\w+) \| (\S+)[^|]*\| (\w+) \| (\S+) \|$", text, re.M)
    component = {j: name for name, joints in COMPONENTS.items() for j in joints}
    assert len(rows) == len(JOINT_NAMES)
    for idx, name, parent, comp, beta in rows:
        j = int(idx)
        assert name == JOINT_NAMES[j]
        assert int(parent.replace("−", "-")) == PARENTS[j]
        assert comp == component[j]
        assert int(beta.replace("−", "-").replace("+", "")) == BETA[j]
