"""nav/orb.py: ORB-SLAM3's feature budget per pixel, the settings' checks, and the matcher."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from nav.errors import ConfigError
from nav.orb import ORBSettings, detect, features_for, ratio_matches


def test_the_feature_budget_is_orb_slam3s_per_pixel():
    assert features_for(752, 480) == 1000  # EuRoC: ORBextractor.nFeatures 1000
    assert features_for(640, 480) == 851 and features_for(320, 240) == 213


@pytest.mark.parametrize("field,value", [("n_features", 0), ("scale_factor", 1.0), ("n_levels", 0),
                                         ("patch_size", 1), ("fast_threshold", -1)])
def test_a_bad_setting_names_its_field(field, value):
    with pytest.raises(ConfigError, match=rf"ORBSettings\.{field}\b"):
        ORBSettings(**{field: value})


def test_a_shifted_texture_matches_itself_at_the_shift():
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.integers(0, 256, (260, 340), dtype=np.uint8), (0, 0), 1.5)
    tex = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX)
    a, b = tex[10:250, 10:330], tex[10:250, 17:337]  # b is a seen 7 px further right: features move left
    orb = ORBSettings(n_features=300).make()
    fa, fb = detect(orb, np.ascontiguousarray(a)), detect(orb, np.ascontiguousarray(b))
    pairs = ratio_matches(fa, fb, 0.8)
    assert len(pairs) > 50
    dx = fb.xy[pairs[:, 1], 0] - fa.xy[pairs[:, 0], 0]
    assert np.median(dx) == pytest.approx(-7.0, abs=0.5)
    assert len(ratio_matches(fa, fb, 0.3)) < len(pairs)  # a stricter ratio keeps fewer
