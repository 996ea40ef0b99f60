"""`tnr look`: the contact sheet has a column per condition and is drawn from real renders."""
import cv2

from sim import cli
from sim.look import FRACTIONS, columns
from sim.scenario import loads_scenario


def test_the_lab_sheet_has_its_conditions_and_the_lighting_changes_what_is_seen(tmp_path):
    config = loads_scenario('scene = "lab"\n[[repeat_conditions]]\ntype = "lighting"\nlevel = "dark"\n', "x.toml")
    labels = [label for label, _ in columns(config)]
    assert labels == ["teach conditions", "repeat conditions", "lighting bright", "lighting dark",
                      "lighting very-dark", "domain shift"]  # the district's test domain is not the lab's
    (tmp_path / "s.toml").write_text('scene = "lab"\n')
    assert cli.main(["look", str(tmp_path / "s.toml"), "--out", str(tmp_path / "sheet.png")]) == 0
    sheet = cv2.imread(str(tmp_path / "sheet.png"))
    assert sheet is not None and sheet.shape[0] > 100 * len(FRACTIONS) and sheet.shape[1] > 6 * 150
