"""The navigation computer's output is byte for byte what it was: the replay of a fixed run folder
(``tests.helpers.golden_replay``: regenerated from fixed inputs) gives the SHA-256 digests
committed in ``tests/data/golden_replay.json``, for both estimators and with carrier smoothing.
Reference: the digests written by ``python -m tests.helpers.golden_replay --update`` at the last
deliberate output change (a structural change must leave them alone)."""

from __future__ import annotations

import json

import pytest

from tests.helpers.golden_replay import GOLDEN, digests


@pytest.mark.integration
def test_replay_of_the_fixed_run_folder_is_unchanged(tmp_path):
    want = json.loads(GOLDEN.read_text())
    # WHEN the fixed run folder is replayed by today's code
    got = digests(tmp_path)
    # THEN every CSV has the committed digest (and the run is not trivial)
    for tag, files in want.items():
        assert int(got[tag]["rows"]) > 1000, tag
        for name, digest in files.items():
            assert got[tag][name] == digest, (
                f"{tag}: {name} changed; if deliberate, regenerate with "
                "`python -m tests.helpers.golden_replay --update` in its own commit")
