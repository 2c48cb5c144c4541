"""lane.config: a partial mapping changes only its keys; wrong keys and types are refused by name."""

import json

import pytest

from lane.config import LaneConfig


def test_a_partial_mapping_changes_only_its_keys_and_round_trips():
    cfg = LaneConfig.from_dict({"tracking": {"car_width_m": 2.0}, "hud": {"inset": False}})
    assert cfg.tracking.car_width_m == 2.0 and cfg.hud.inset is False
    default = LaneConfig()
    assert cfg.geometry == default.geometry and cfg.tracking.gate_lateral_m == default.tracking.gate_lateral_m
    again = LaneConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))      # through JSON, as the API sends it
    assert again == cfg


@pytest.mark.parametrize("data, names", [
    ({"trakcing": {}}, "`config`: trakcing"),
    ({"tracking": {"car_width": 2}}, "`config.tracking`: car_width"),
    ({"tracking": {"car_width_m": "2"}}, "`config.tracking.car_width_m` must be a number"),
    ({"tracking": {"car_width_m": True}}, "`config.tracking.car_width_m` must be a number"),
    ({"hud": {"inset": 1}}, "`config.hud.inset` must be true or false"),
    ({"geometry": {"override_vanishing_point_frac": ["a", 1]}}, "must be a list of numbers"),
    ({"hud": []}, "`config.hud` must be a JSON object"),
], ids=["section", "key", "string", "bool for number", "number for bool", "list", "not an object"])
def test_mistakes_are_refused_by_name(data, names):
    with pytest.raises(ValueError, match=names.replace("[", r"\[").replace("(", r"\(")):
        LaneConfig.from_dict(data)


def test_a_file_that_is_not_json_is_one_clear_error(tmp_path):
    bad = tmp_path / "c.json"
    bad.write_text("{not json", encoding="utf-8")
    with pytest.raises(ValueError, match="cannot read config file"):
        LaneConfig.from_file(bad)
    good = tmp_path / "g.json"
    good.write_text(json.dumps({"search": {"n_windows": 12}}), encoding="utf-8")
    assert LaneConfig.from_file(good).search.n_windows == 12
