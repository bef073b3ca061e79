"""The study server end to end over loopback: simulated participants, faults, isolation."""

from __future__ import annotations

import asyncio
import json
import urllib.request

import numpy as np
import pytest

from soaprl.server.client import SimulatedParticipant
from soaprl.store.sessions import read_session, verify_session
from tests.server.conftest import ADMIN


def _sessions(server):
    return sorted((server.root / "sessions").glob("*.db"))


def test_simulated_participants_teach_a_study_end_to_end(server_factory):
    server = server_factory(participants=2, episodes=3)
    tokens = server.tokens()
    assert len(tokens) == 2
    for i, token in enumerate(tokens):
        p = SimulatedParticipant(server.url, token, teacher="noisy", seed=i)
        p.consent()
        asyncio.run(p.teach())
        assert p.stats.episodes == 3 and not p.stats.errors
        assert p.questionnaire()["completion_code"] == "SOAP-4711"
    files = _sessions(server)
    assert len(files) == 2
    for f in files:
        verify_session(f)
        s = read_session(f)
        assert len(s.episodes) == 3 and s.episodes[-1].green_light
        assert s.config["study"]["name"] == "pilot"
        assert {s.config["study"]["condition"] for s in map(read_session, files)} == {"fast", "slow"}
    req = urllib.request.Request(server.url + "/admin/api/progress",
                                 headers={"authorization": f"Bearer {ADMIN}"})
    rows = json.loads(urllib.request.urlopen(req).read())["participants"]
    assert [r["progress"]["cartpole"]["episodes"] for r in rows] == [3, 3]
    csv = urllib.request.urlopen(server.url + f"/admin/download/answers.csv?token={ADMIN}").read()
    assert b"tlx_mental" in csv and b"comments" in csv
    for path in ("/admin", "/admin/api/progress", "/admin/download/answers.csv"):
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(server.url + path)
        assert err.value.code == 403
