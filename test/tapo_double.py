"""An in-process double of pytapo for the Tapo tests: its method names and its error texts."""

from __future__ import annotations

import json
import math

try:  # what pytapo really raises when the camera is unreachable
    from requests.exceptions import ConnectionError as NetError
except ImportError:  # pragma: no cover - requests comes with pytapo
    NetError = ConnectionError


def pytapo_error(code: int, method: str = "motorMove", msg: str | None = None) -> Exception:
    """An exception worded exactly as pytapo's ``executeFunction`` words it."""
    from_codes = {
        -64304: "Maximum Pan/Tilt range reached (MOTOR_LOCKED_ROTOR)",
        -64324: "Privacy mode is ON, not able to execute",
        -64303: "MOTOR_BUSY",
        -40106: "UNSUPPORTED_METHOD",
    }
    data = {"method": method, "result": {}, "error_code": code}
    return Exception(f"Error: {msg or from_codes.get(code, code)}, Response: {json.dumps(data)}")


class FakeTapo:
    """Stands in for ``pytapo.Tapo``: relative moves in degrees, end stops, calibration.

    ``x`` positive turns right (clockwise from above), ``y`` positive tilts up, as pytapo.
    The true position is kept in pytapo's frame; a move past the mechanical range goes to the
    end stop and raises -64304, as the camera does. ``slip`` scales every real move (a
    motor that loses steps), so dead reckoning drifts.
    """

    def __init__(self, x_range=(-170, 170), y_range=(-40, 40), slip=1.0):
        self.x_range, self.y_range, self.slip = x_range, y_range, slip
        self.x = self.y = 0.0
        self.calls: list[tuple] = []
        self.fail_next: list[Exception] = []

    def moveMotor(self, x, y):
        self.calls.append(("moveMotor", x, y))
        if self.fail_next:
            raise self.fail_next.pop(0)
        nx, ny = self.x + x * self.slip, self.y + y * self.slip
        cx = min(max(nx, self.x_range[0]), self.x_range[1])
        cy = min(max(ny, self.y_range[0]), self.y_range[1])
        self.x, self.y = cx, cy
        if (cx, cy) != (nx, ny):
            raise pytapo_error(-64304)
        return {"error_code": 0}

    def calibrateMotor(self):
        self.calls.append(("calibrateMotor",))
        self.x = self.y = 0.0
        return {"error_code": 0}

    def true_pan_tilt(self) -> tuple[float, float]:
        """Truth in the package convention (pan + = left, tilt + = down)."""
        return -math.radians(self.x), -math.radians(self.y)
