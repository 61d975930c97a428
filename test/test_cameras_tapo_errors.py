"""Tapo error taxonomy: each pytapo or network failure gets a kind and advice."""

from __future__ import annotations

import pytest
from tapo_double import NetError, pytapo_error

from saccade_ros.cameras.tapo_errors import (
    BUSY,
    CREDENTIALS,
    END_STOP,
    LOCKOUT,
    MISSING_PYTAPO,
    PRIVACY,
    THIRD_PARTY,
    UNREACHABLE,
    UNSUPPORTED,
    classify_error,
)


@pytest.mark.parametrize(
    ("err", "kind", "advice"),
    [
        (Exception("Invalid authentication data"), CREDENTIALS, "TP-Link"),
        (Exception("error_code=-40211 pake_register failed"), THIRD_PARTY, "Tapo Lab"),
        (Exception("Temporary Suspension: Try again in 1800 seconds"), LOCKOUT, "1800 s"),
        (NetError("Connection refused"), UNREACHABLE, "IP address"),
        (TimeoutError("timed out"), UNREACHABLE, "powered"),
        (pytapo_error(-64304), END_STOP, "re-zeroing"),
        (pytapo_error(-64324), PRIVACY, "privacy mode off"),
        (pytapo_error(-64303), BUSY, "patrol"),
        (pytapo_error(-40106), UNSUPPORTED, "no motor"),
        (ImportError("No module named 'pytapo'"), MISSING_PYTAPO, "pytapo==3.4.30"),
    ],
)
def test_each_error_has_a_kind_and_says_what_to_do(err, kind, advice):
    problem = classify_error(err, "192.0.2.10")
    assert problem.kind == kind
    assert advice in problem.message


def test_real_pytapo_messages_are_understood():
    pytapo = pytest.importorskip("pytapo")
    for name in ("moveMotor", "calibrateMotor"):  # the methods FakeTapo stands in for
        assert callable(getattr(pytapo.Tapo, name, None)), name
    sent = []

    class Wire(pytapo.Tapo):
        def __init__(self):  # no network: skip the login in Tapo.__init__
            self.childID = None

        def performRequest(self, requestData, loginRetryCount=0):
            sent.append(requestData)
            return {"result": {"responses": [{"method": "motorMove", "error_code": -64304}]}}

    with pytest.raises(Exception) as info:
        Wire().moveMotor(-12, 3)
    req = sent[0]["params"]["requests"][0]
    move = {"x_coord": "-12", "y_coord": "3"}  # pytapo sends strings
    assert req == {"method": "motorMove", "params": {"motor": {"move": move}}}
    assert classify_error(info.value).kind == END_STOP
