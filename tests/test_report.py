"""The report's display of the summary (service.report): SI fields at the display's units by their
name's suffix, and plain words for Python's literals. Expected values computed by hand from the
SI values (1 bar = 1e5 Pa, 1 mm = 1e-3 m, 1 L/min = 1/6e4 m^3/s)."""
from __future__ import annotations

import math

from service.report import display_field, plain


def test_fields_at_display_units():
    assert display_field("p_min_pa", 1.5e5) == ("p min", "1.5 bar")
    assert display_field("max_tool_error_m", 1.2e-4) == ("max tool error", "0.12 mm")
    assert display_field("feed_m_s", 0.002) == ("feed", "2 mm/s")
    assert display_field("peak_flow_m3_s", 1e-3) == ("peak flow", "60 L/min")
    assert display_field("max_tool_orientation_error_rad", math.pi / 180) == ("max tool orientation error", "1 deg")
    assert display_field("valve_saturation_fraction", 0.25) == ("valve saturation", "25 %")
    assert display_field("segment_durations_s", [1.5, 2.0]) == ("segment durations", "1.5 s, 2 s")
    assert display_field("seed", 3) == ("seed", "3")


def test_plain_words():
    assert [plain(True), plain(False), plain(None), plain(float("nan")), plain([])] == ["yes", "no", "—", "—", "none"]
    assert plain({"passed": True, "note": None}) == "passed: yes; note: —"
    assert plain("<b>") == "&lt;b&gt;"  # escaped for the page
