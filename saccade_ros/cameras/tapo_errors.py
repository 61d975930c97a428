"""Tapo pan/tilt errors: the kinds of pytapo failure and the advice each one gets.

pytapo raises plain ``Exception``s whose text carries the camera's error code;
:func:`classify_error` turns them (and network errors) into a :class:`TapoError` that says
what happened, what the user should do and whether retrying may help.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

#: The pytapo release the driver is checked against (pip install advice).
PYTAPO_PIN = "pytapo==3.4.30"

# Error kinds (TapoError.kind).
CREDENTIALS = "credentials"
THIRD_PARTY = "third_party"
LOCKOUT = "lockout"
UNREACHABLE = "unreachable"
END_STOP = "end_stop"
BUSY = "busy"
PRIVACY = "privacy"
PRIVACY_ZONE = "privacy_zone"
UNSUPPORTED = "unsupported"
MISSING_PYTAPO = "missing_pytapo"
REFUSED = "refused"


@dataclass(frozen=True)
class TapoError:
    """A pytapo failure, classified.

    Attributes
    ----------
    kind : str
        One of the kind constants of this module (``credentials``, ``end_stop``, ...).
    message : str
        What happened and what the user should do (never contains a password).
    retry_after : float | None
        Seconds after which trying again may help; None = do not retry (user must act).
    code : int | None
        The Tapo error code when there was one (e.g. -64304).
    """

    kind: str
    message: str
    retry_after: float | None
    code: int | None = None


_CODE_RE = re.compile(r'"error_code":\s*(-?\d+)|error_code=(-?\d+)')
_SUSPENSION_RE = re.compile(r"Try again in (\d+) seconds")


def error_code(err: BaseException) -> int | None:
    """The Tapo error code in a pytapo exception (``"error_code": -64304`` in its text)."""
    code = getattr(err, "code", None)
    if isinstance(code, int):
        return code
    m = _CODE_RE.search(str(err))
    if m:
        return int(m.group(1) or m.group(2))
    return None


def classify_error(err: BaseException, host: str = "the camera") -> TapoError:
    """Turn a pytapo (or network) exception into a :class:`TapoError` with advice.

    pytapo raises plain ``Exception`` with texts such as ``"Invalid authentication data"``
    or ``"Error: Maximum Pan/Tilt range reached (MOTOR_LOCKED_ROTOR), Response: {...
    "error_code": -64304}"``; ``requests`` raises ``OSError`` subclasses when the camera
    cannot be reached.
    """
    text = str(err)
    code = error_code(err)
    if isinstance(err, ImportError):
        return TapoError(
            MISSING_PYTAPO,
            f"pytapo is not installed, so pan/tilt is off (frames still work): "
            f"pip install {PYTAPO_PIN}",
            None,
        )
    if code == -64304 or "MOTOR_LOCKED_ROTOR" in text:
        return TapoError(
            END_STOP,
            "the camera hit its end stop (error -64304, maximum pan/tilt range reached): the "
            "dead-reckoned position had drifted or the target is outside the mechanical range; "
            "re-zeroing by calibration. If it repeats, narrow pan_min/pan_max/tilt_min/tilt_max",
            0.0,
            -64304,
        )
    m = _SUSPENSION_RE.search(text)
    if m or "Temporary Suspension" in text:
        wait = float(m.group(1)) if m else 1800.0
        return TapoError(
            LOCKOUT,
            f"{host} locked logins after failed attempts; it accepts them again in "
            f"{wait:.0f} s. Check control_user/control_password meanwhile (every failed try "
            "extends the lock)",
            wait,
            code,
        )
    if code == -40211 or "pake_register failed" in text:
        return TapoError(
            THIRD_PARTY,
            f"{host} refuses third-party logins: turn on Third-Party Compatibility in the Tapo "
            "app (Me > Tapo Lab > Third-Party Compatibility), wait a minute, restart the driver",
            None,
            code,
        )
    if "Invalid authentication data" in text or code in (-40209, -40411, -40401, 401, -1501):
        return TapoError(
            CREDENTIALS,
            f"{host} rejected the pan/tilt login: set control_user to 'admin' and "
            "control_password to your TP-Link (Tapo app) account password, not the camera "
            "account; also make sure Third-Party Compatibility is on in the Tapo app (Me > "
            "Tapo Lab > Third-Party Compatibility). The driver stops trying (the camera locks "
            "out repeated failed logins)",
            None,
            code,
        )
    if code == -64324:
        return TapoError(
            PRIVACY,
            f"{host} is in privacy mode and refuses moves: turn privacy mode off in the Tapo "
            "app (camera > Privacy mode)",
            5.0,
            code,
        )
    if code == -64336:
        return TapoError(
            PRIVACY_ZONE,
            "the camera refused the move: the target lies in a privacy zone set in the Tapo "
            "app; remove the zone or narrow the pan/tilt limits",
            None,
            code,
        )
    if code == -64303:
        return TapoError(
            BUSY,
            "the motor is busy (patrol/cruise, motion tracking or a move in progress); turn "
            "off patrol and 'Smart Track' in the Tapo app. Retrying",
            1.0,
            code,
        )
    if code in (-40105, -40106, -40210) or "Method does not exist" in text:
        return TapoError(
            UNSUPPORTED,
            f"{host} does not accept pan/tilt commands (error {code}): it has no motor "
            "(e.g. C100/C110) or its firmware does not expose motorMove; use a C200/C210-class "
            "camera or set driver: sim",
            None,
            code,
        )
    if isinstance(err, OSError) or "Failed to establish a new connection" in text:
        return TapoError(
            UNREACHABLE,
            f"{host} is unreachable for pan/tilt ({type(err).__name__}): check the IP "
            "address, that the camera is powered and on this network, and that TCP port 443 "
            "is not blocked. Retrying",
            1.0,
            code,
        )
    return TapoError(
        REFUSED,
        f"the camera refused the command (error {code}): {_scrub(text)}. Update the camera "
        "firmware in the Tapo app; if it persists, report the error code",
        5.0,
        code,
    )


def _scrub(text: str, limit: int = 160) -> str:
    """First ``limit`` characters of an error text, without JSON payload noise."""
    text = text.split(", Response:")[0]
    return text[:limit]
