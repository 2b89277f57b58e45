"""What each supported Hokuyo model reports in its `PP` reply, how it starts up, what the values
that are not ranges mean, and how far it sees.

Only the emulated Hokuyo and the simulator read `MODELS` and `WIRE_CODES`: the real driver never
assumes a model, it asks the sensor (`PP`) and looks its MODL up in the other two tables. Values:
docs/design/protocols.md#pp-values (the URG-04LX from Hokuyo's URG Network wiki, the UTM-30LX-EW
and UST-10LX from public PP dumps).

`beam_codes(modl)`: which raw values below DMIN or above DMAX say something, and what
(`drivers.types.Beam`); every value from DMIN to DMAX is a range and every other value is
ERROR. A model not listed has no codes: only its ranges are ranges. Never guess toward free
space: a code goes in as NO_ECHO only where a source says it means nothing there.

`detection_range(modl)`: the datasheet's guaranteed detection range on a white and on a dark
(10 % reflectance) surface, how far a beam without an echo proves the space free. None for a
model not listed here: its no-echo beams prove nothing.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from drivers.types import Beam, LidarParams

MODELS: dict[str, LidarParams] = {
    "UST-10LX": LidarParams("UST-10LX", 0.020, 30.0, 1440, 0, 1080, 540, 2400),
    "UTM-30LX": LidarParams("UTM-30LX-EW", 0.023, 60.0, 1440, 0, 1080, 540, 2400),
    "URG-04LX": LidarParams("URG-04LX(Hokuyo Automatic Co.,Ltd.)", 0.020, 5.6, 1024, 44, 725, 384, 600),
}

# The URG-04LX falls back to SCIP 1.1 at every power-up and must be switched with `SCIP2.0`.
STARTS_IN_SCIP1 = frozenset({"URG-04LX"})

# The MODL strings (up to any "(maker)" suffix) each key of `MODELS` answers to. Exact names only:
# a model merely resembling a known one may have other codes and another range.
_MODL_NAMES: dict[str, str] = {
    "UST-10LX": "UST-10LX",
    "UTM-30LX": "UTM-30LX",
    "UTM-30LX-EW": "UTM-30LX",
    "URG-04LX": "URG-04LX",
}

# The reflectance of the white reference the datasheets measure on (Kent paper, about 90 %) and
# of their dark one.
WHITE_REFLECTANCE = 0.9
DARK_REFLECTANCE = 0.1


@dataclass(frozen=True, slots=True)
class DetectionRange:
    """A model's guaranteed detection range on the datasheet's white and dark references."""

    white_m: float
    dark_m: float


_DETECTION: dict[str, DetectionRange] = {
    # Hokuyo UST-10LX specification (hokuyo-aut.jp product page serial=167, spec C-42-04077, as
    # two public copies quote it): 0.06 to 10 m on white Kent sheet, 0.06 to 4 m at 10 % diffuse
    # reflectance; 30 m is only the largest value it outputs.
    "UST-10LX": DetectionRange(10.0, 4.0),
    # Hokuyo UTM-30LX-EW specification (hokuyo-aut.jp serial=170, as a public catalogue quotes
    # it): 0.1 to 30 m guaranteed on white Kent sheet, 60 m the largest output. No dark figure
    # was found: the returned power falls as reflectance / range**2, so the range goes as
    # sqrt(reflectance), 30 m * sqrt(0.1 / 0.9) = 10 m, more pessimistic than the UST-10LX's
    # own pair (10 m to 4 m, where the rule says 3.3 m).
    "UTM-30LX": DetectionRange(30.0, 10.0),
    # URG-04LX: 4 m on white is what public summaries give (the URG-04LX-UG01 as 0.02 to 4 m);
    # the datasheet itself was not found (UNCONFIRMED); 5.6 m is only its largest output. No
    # dark figure: by the same sqrt rule, 4 m * sqrt(0.1 / 0.9) = 1.33 m, rounded down.
    "URG-04LX": DetectionRange(4.0, 1.3),
}


_NO_ECHO, _TOO_NEAR, _ERROR = Beam.NO_ECHO, Beam.TOO_NEAR, Beam.ERROR

# Sources: [SPEC p12] Hokuyo's "Communication Protocol Specification for SCIP2.0", C-42-03320B,
# tables 3 and 4 (the page's text is public in the URG-04LX-UG01 manual; the table and every
# source: docs/design/protocols.md#range-codes);
# [hokuyo_node] ros-drivers/hokuyo_node's hokuyo.cpp, which maps them to REP 117's values.
_CODES: dict[str, dict[int, Beam]] = {
    "URG-04LX": {
        # "Detected object is possibly at 22 m": an echo from beyond DMAX (5.6 m). A URG-04LX-UG01
        # facing open directions of a room returns mostly this (gbiggs/hokuyoaist issue 1);
        # hokuyo_node publishes +Inf. Sure enough for free space within the dark range (1.3 m).
        0: _NO_ECHO,
        # "Reflected light has low intensity": hokuyo_node publishes NaN. A weak echo may be a
        # dark thing near: not proof of free space.
        1: _ERROR, 2: _ERROR,
        # "Others" in [SPEC p12] (hokuyo_node's comment says "possibly at 5.7 m"; the sources
        # disagree, so the safe reading).
        6: _ERROR,
        7: _ERROR,  # the steps either side have errors
        8: _ERROR,  # intensity difference of two waves
        9: _ERROR,  # the same step had an error in the last two scans
        **{code: _ERROR for code in range(10, 18)},  # others
        18: _ERROR,  # strong reflective object
        19: _ERROR,  # non-measurable step
        # No code says "too near": a covered URG-04LX window reads as errors.
    },
    "UTM-30LX": {
        1: _NO_ECHO,  # "No object in the range" [SPEC p12]; hokuyo_node: +Inf
        2: _TOO_NEAR,  # "Object is too near (internal error)"; hokuyo_node: -Inf
        3: _ERROR,  # "Measurement error (may be due to interference)"
        # "Object out of range (at the near end)": hokuyo_node publishes NaN with a to-do; an
        # object nearer than the minimum is what too near means, and the stricter reading.
        4: _TOO_NEAR,
        5: _ERROR,  # "Other errors"
    },
    "UST-10LX": {
        # No Hokuyo table was found for the UST series. 65533 is what a beam that meets no wall
        # reads, by one public driver's observation of a UST-10LX and one
        # public simulator that cites the UST-10LX specification C-42-04077 for it; the same
        # simulator gives 4 for a wall nearer than 21 mm. 65534 and 65535 rest on the one driver
        # alone: errors until a second source says what they are.
        65533: _NO_ECHO,
        4: _TOO_NEAR,
        65534: _ERROR, 65535: _ERROR,
    },
}

# What the emulated sensor sends for a beam of each class: a code `_CODES` gives that class,
# and for a class a model has no code for, one of its errors.
WIRE_CODES: dict[str, Mapping[Beam, int]] = {
    "URG-04LX": MappingProxyType({_NO_ECHO: 0, _TOO_NEAR: 19, _ERROR: 19}),
    "UTM-30LX": MappingProxyType({_NO_ECHO: 1, _TOO_NEAR: 2, _ERROR: 3}),
    # 1: below DMIN and claimed by no source, so an error by the rule, not by a guess.
    "UST-10LX": MappingProxyType({_NO_ECHO: 65533, _TOO_NEAR: 4, _ERROR: 1}),
}


def model_key(modl: str) -> str | None:
    """The key of `MODELS` a PP MODL names, or None for a model not described here."""
    return _MODL_NAMES.get(modl.split("(", 1)[0].strip())


def beam_codes(modl: str) -> Mapping[int, Beam]:
    """The raw values below DMIN or above DMAX that a PP MODL's model gives a meaning to
    (empty for a model not described here); every other such value is ERROR."""
    key = model_key(modl)
    return MappingProxyType(_CODES[key] if key is not None else {})


def detection_range(modl: str) -> DetectionRange | None:
    """The datasheet detection ranges of the model a PP MODL names; None if unknown."""
    key = model_key(modl)
    return None if key is None else _DETECTION[key]
