"""The error hierarchy. The CLI turns any of these into one line and exit code 2."""


class BallplateError(Exception):
    """Base of every error the user can cause or fix (bad input, missing device...)."""


class ConfigError(BallplateError):
    """A rig/controller configuration that is malformed or physically impossible."""


class WorkspaceError(BallplateError):
    """A pose the mechanism cannot reach (the sketch's acos would return NaN)."""


class CalibrationError(BallplateError):
    """A calibration that cannot be computed, loaded, or does not fit the camera."""


class ProtocolError(BallplateError):
    """A peer that does not speak the expected protocol (firmware link, Pixy2)."""


class DeviceError(BallplateError):
    """A port or device that is missing, busy, or stopped answering."""


class DatasetError(BallplateError):
    """A dataset, image folder or video that cannot be read."""


class ControllerError(BallplateError):
    """An unknown controller, a bad parameter, or a controller that failed at run time."""


class TrajectoryError(BallplateError):
    """A reference trajectory that cannot be parsed or leaves the plate."""


class RigStoppedError(DeviceError):
    """The rig stopped the run itself (the firmware's watchdog HOLD, ESTOP, FAULT, or a reset)."""


class ClusterError(BallplateError):
    """A sweep's cluster that cannot be reached, has no workers, runs other code, or was lost mid-sweep."""
