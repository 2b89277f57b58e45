"""The car's configuration: `config.toml` in, frozen typed dataclasses out.

Owns the schema (`sections`: one dataclass a table, every key with its default, bounds and
description; `keys`: how a key is declared and checked), loading (`loading`: validation, the
preset applied, removed keys dropped with a warning), the presets (`presets`: seed and best
side by side), and writing (`writing`: a table as TOML text; `edit`: values edited into a file
in place, comments kept). Every error is a `ConfigError` that names the key.

Must not import anything of the package but `racecar.errors`: every other layer reads its
settings from here, so this one knows nothing of devices, control or tools.

The names most code needs are re-exported here: `from racecar.config import Config, load_config`.
"""

from racecar.config.keys import KeySpec, Options, param, parse_section, schema
from racecar.config.loading import (
                                    REMOVED_KEYS,
                                    REPO_CONFIG,
                                    SYSTEM_CONFIG,
                                    default_config_path,
                                    load_config,
                                    load_file,
                                    parse_config,
)
from racecar.config.presets import Preset, preset_values
from racecar.config.sections import (
                                    ABS_RX,
                                    ABS_Y,
                                    BTN_TL,
                                    BTN_TR,
                                    JOYSTICK_MAX_TIMEOUT_S,
                                    ActuationConfig,
                                    ActuationMode,
                                    CalibrateConfig,
                                    CarConfig,
                                    Config,
                                    DaemonConfig,
                                    DriveConfig,
                                    DriveMode,
                                    FitMethod,
                                    FollowSide,
                                    JoystickConfig,
                                    LidarConfig,
                                    LiveViewConfig,
                                    LogConfig,
                                    NoEcho,
                                    PidConfig,
                                    SafetyConfig,
                                    SafetyMethod,
                                    SpeedConfig,
                                    SpeedSource,
                                    SteeringConfig,
                                    SteeringLaw,
                                    StoppingModel,
                                    VescConfig,
                                    WallFollowConfig,
)
from racecar.config.writing import to_toml
from racecar.errors import ConfigError

__all__ = [
    "ABS_RX", "ABS_Y", "BTN_TL", "BTN_TR", "JOYSTICK_MAX_TIMEOUT_S", "REMOVED_KEYS", "REPO_CONFIG",
    "SYSTEM_CONFIG",
    "ActuationConfig", "ActuationMode", "CalibrateConfig", "CarConfig", "Config", "ConfigError",
    "DaemonConfig", "DriveConfig", "DriveMode", "FitMethod", "FollowSide", "JoystickConfig",
    "KeySpec", "LidarConfig", "Options", "LiveViewConfig", "LogConfig", "NoEcho", "PidConfig", "Preset",
    "SafetyConfig", "SafetyMethod", "SpeedConfig", "SpeedSource", "SteeringConfig",
    "SteeringLaw", "StoppingModel", "VescConfig", "WallFollowConfig", "WindowConfig",
    "RecoveryConfig", "default_config_path",
    "load_config", "load_file", "param", "parse_config", "parse_section", "preset_values",
    "schema", "to_toml",
]
