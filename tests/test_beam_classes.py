"""What each raw value decodes to, per model: a range, no echo, too near or an error.

The expected classes below are written out from the sources docs/design/protocols.md cites (the SCIP 2.0
specification's tables 3 and 4 for the URG-04LX and UTM-30LX, the thin public evidence for the
UST-10LX), not read back from `drivers.hokuyo_models`, so a change to the table that the
sources do not support fails here. Every value a 3- or 2-character stream can carry is decoded
once, through the converter the driver uses.
"""

from __future__ import annotations

import numpy as np
import pytest

from drivers.hokuyo_models import MODELS, WIRE_CODES, beam_codes, detection_range
from drivers.scip import ScanBlock
from drivers.scip_convert import ScanConverter
from drivers.types import Beam, LidarParams

R, N, T, E = Beam.RANGE, Beam.NO_ECHO, Beam.TOO_NEAR, Beam.ERROR

# (model, raw value, class): every documented code, the edges of the range interval, and
# values nobody documents.
CASES = [
    # URG-04LX: [SPEC p12] table 3. 0 "possibly at 22 m" is no echo; the rest are errors.
    *[("URG-04LX", code, N if code == 0 else E) for code in range(0, 20)],
    ("URG-04LX", 20, R), ("URG-04LX", 5600, R), ("URG-04LX", 5601, E), ("URG-04LX", 65533, E),
    # UTM-30LX: table 4. 1 no object in range, 2 and 4 too near, 3 and 5 errors.
    ("UTM-30LX", 0, E), ("UTM-30LX", 1, N), ("UTM-30LX", 2, T), ("UTM-30LX", 3, E),
    ("UTM-30LX", 4, T), ("UTM-30LX", 5, E), ("UTM-30LX", 6, E), ("UTM-30LX", 22, E),
    ("UTM-30LX", 23, R), ("UTM-30LX", 60000, R), ("UTM-30LX", 60001, E), ("UTM-30LX", 65533, E),
    # UST-10LX: 65533 no echo, 4 too near; 65534, 65535 and all else outside 20..30000 errors.
    ("UST-10LX", 0, E), ("UST-10LX", 1, E), ("UST-10LX", 4, T), ("UST-10LX", 19, E),
    ("UST-10LX", 20, R), ("UST-10LX", 30000, R), ("UST-10LX", 30001, E),
    ("UST-10LX", 65532, E), ("UST-10LX", 65533, N), ("UST-10LX", 65534, E),
    ("UST-10LX", 65535, E), ("UST-10LX", 65536, E), ("UST-10LX", (1 << 18) - 1, E),
]

# A model this project has no table for, with a URG-like geometry.
UNKNOWN = LidarParams("UBG-04LX-F01", 0.020, 5.6, 1024, 44, 725, 384, 600)


def decode(params: LidarParams, values: np.ndarray, two_char: bool = False,
           detection_range_m: float = 0.0):
    command = "MS" if two_char else "MD"
    block = ScanBlock(echo=command, command=command, status="99", start=0, end=values.size - 1,
                      cluster=1, remaining=0, timestamp_ms=0,
                      distances_mm=values.astype(np.uint32))
    converter = ScanConverter(params, 0, values.size - 1, 1, two_char=two_char,
                              detection_range_m=detection_range_m)
    return converter.to_scan(block, 0.0, 0)


def every_value(two_char: bool = False) -> np.ndarray:
    return np.arange(1 << (12 if two_char else 18), dtype=np.uint32)


@pytest.mark.parametrize(("model", "raw", "expected"), CASES)
def test_each_documented_value_decodes_to_its_class(model: str, raw: int, expected: Beam) -> None:
    scan = decode(MODELS[model], every_value())
    assert scan.beams[raw] == expected
    assert np.isnan(scan.ranges_m[raw]) == (expected != R)


@pytest.mark.parametrize("model", sorted(MODELS))
@pytest.mark.parametrize("two_char", [False, True])
def test_outside_the_ranges_only_the_tables_codes_are_anything_but_errors(model: str,
                                                                          two_char: bool) -> None:
    params = MODELS[model]
    values = every_value(two_char)
    beams = decode(params, values, two_char).beams
    dmin, dmax = round(params.range_min_m * 1000), round(params.range_max_m * 1000)
    outside = (values < dmin) | (values > dmax)
    codes = beam_codes(params.model)
    coded = np.isin(values, list(codes))
    assert (beams[outside & ~coded] == E).all()
    assert (beams[~outside] == R).all()
    for code, beam in codes.items():
        if code < values.size:  # 65533 cannot be sent in 2 characters
            assert beams[code] == beam


def test_an_unknown_model_decodes_only_its_ranges() -> None:
    values = every_value()
    scan = decode(UNKNOWN, values, detection_range_m=8.0)
    assert beam_codes(UNKNOWN.model) == {} and detection_range(UNKNOWN.model) is None
    in_range = (values >= 20) & (values <= 5600)
    assert (scan.beams[in_range] == R).all() and (scan.beams[~in_range] == E).all()
    assert scan.detection_range_m == 0.0  # no no-echo beam, and nothing proven free


@pytest.mark.parametrize("model", sorted(MODELS))
def test_scans_carry_the_dark_range_unless_the_config_overrides_it(model: str) -> None:
    params = MODELS[model]
    ranges = detection_range(params.model)
    assert ranges is not None and 0.0 < ranges.dark_m < ranges.white_m <= params.range_max_m
    values = np.array([1000], dtype=np.uint32)
    assert decode(params, values).detection_range_m == ranges.dark_m
    assert decode(params, values, detection_range_m=2.5).detection_range_m == 2.5


def test_models_are_known_by_their_exact_pp_names() -> None:
    assert beam_codes("URG-04LX(Hokuyo Automatic Co.,Ltd.)") == beam_codes("URG-04LX")
    assert beam_codes("UTM-30LX-EW") == beam_codes("UTM-30LX")
    # A name that merely resembles a known model may have other codes: none are assumed.
    assert beam_codes("UST-20LX") == {} and beam_codes("UTM-30LX-F") == {}


@pytest.mark.parametrize("model", sorted(MODELS))
def test_the_emulators_wire_codes_decode_to_their_class(model: str) -> None:
    wire = WIRE_CODES[model]
    beams = decode(MODELS[model], np.array([wire[N], wire[T], wire[E]])).beams.tolist()
    # The URG-04LX has no too-near code: a covered window reads as an error there.
    assert beams == [N, E if model == "URG-04LX" else T, E]


def test_racecar_checks_scan_summary_counts_each_class() -> None:
    from racecar.car.check import _describe_scan

    wire = WIRE_CODES["UST-10LX"]
    values = np.array([1000, 2000, wire[N], wire[N], wire[N], wire[T], wire[E], wire[E]])
    text = _describe_scan(decode(MODELS["UST-10LX"], values))
    assert text.startswith("scan  8 beams: 2 range (25.0 %), 3 no echo (free to 4.0 m), "
                           "1 too near, 2 error, nearest 1.000 m")
