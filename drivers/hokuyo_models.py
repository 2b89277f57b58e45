"""What each supported Hokuyo model reports in its `PP` reply, and how it starts up.

Only the emulated Hokuyo and the simulator read this table: the real driver never assumes a
model, it asks the sensor (`PP`) and uses what it is told. Values: protocols.md §1.9 (the
URG-04LX from Hokuyo's URG Network wiki, the UTM-30LX-EW and UST-10LX from public PP dumps).
"""

from __future__ import annotations

from drivers.types import LidarParams

MODELS: dict[str, LidarParams] = {
    "UST-10LX": LidarParams("UST-10LX", 0.020, 30.0, 1440, 0, 1080, 540, 2400),
    "UTM-30LX": LidarParams("UTM-30LX-EW", 0.023, 60.0, 1440, 0, 1080, 540, 2400),
    "URG-04LX": LidarParams("URG-04LX(Hokuyo Automatic Co.,Ltd.)", 0.020, 5.6, 1024, 44, 725, 384, 600),
}

# The URG-04LX falls back to SCIP 1.1 at every power-up and must be switched with `SCIP2.0`.
STARTS_IN_SCIP1 = frozenset({"URG-04LX"})
