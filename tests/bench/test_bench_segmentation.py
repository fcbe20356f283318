"""The segmentation benchmark's known-scale rows (bench/segmentation.py) on one real pile."""

import json

import pytest

from bench import segmentation
from daemon.training import real_data


@pytest.mark.slow
@pytest.mark.skipif(real_data.real_socks_dir() is None,
                    reason=f"real photographs not found ({real_data.where_looked()})")
def test_a_white_pile_at_a_known_scale(tmp_path, monkeypatch):
    name = "dev/piles-straight_line-20260101_091201.jpg"
    labels = real_data.load_labels()
    monkeypatch.setattr(real_data, "load_labels", lambda: {name: labels[name]})
    monkeypatch.setattr(segmentation, "KNOWN_SCALES_PX_PER_MM", (3.0,))
    result = segmentation.real_piles_at_known_scales(tmp_path)
    json.dumps(result)  # what the bench writes
    row = result["photos"][name]
    assert row["split"] == "tune" and row["socks"] == 10
    assert set(row) == {"split", "socks", "auto@3.0", "sheet@3.0"}
    # the sheet preset was chosen on this pile: one region per sock at its scale
    assert row["sheet@3.0"] == {"regions": 10, "socks_alone": 10, "one_per_sock": True}
    assert result["piles_one_region_per_sock"]["tune"]["sheet"]["3.0"] == 1
    assert (tmp_path / "segmentation_sheet_pile_20260101_091201.png").is_file()
