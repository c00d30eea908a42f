"""The small-pile tracking table of issue #38 item 3b (:mod:`inference.sbc.fidelity`) on synthetic effects: a
size whose effects equal the reference's tracks, one whose effect drowns in its noise or flips sign does not,
lengths compare relative to the size's level, and a table without the reference size is a clear error."""
import pandas as pd
import pytest

from inference.sbc.fidelity import effect_tracking, tracking_summary


def _effects(rows):
    return pd.DataFrame(rows, columns=["n_seeds", "model", "factor", "observable", "effect", "se_paired"])


def test_tracking_accepts_equal_effects_and_rejects_drowned_or_flipped_ones():
    e = _effects([
        (2000, "edem", "a", "repose_angle", 8.0, 0.5), (1000, "edem", "a", "repose_angle", 8.6, 0.5),
        (250, "edem", "a", "repose_angle", 7.0, 0.6),
        (2000, "edem", "b", "repose_angle", 1.6, 0.3), (1000, "edem", "b", "repose_angle", 1.4, 0.3),
        (250, "edem", "b", "repose_angle", 0.5, 1.4),  # within 2 s.e. of the reference, but drowned: no information
        (2000, "edem", "c", "repose_angle", 1.5, 0.3), (1000, "edem", "c", "repose_angle", -1.5, 0.3),  # flipped
        (250, "edem", "c", "repose_angle", 1.4, 0.3),
    ])
    t = effect_tracking(e, "edem", ["repose_angle"])
    got = {(r.n_seeds, r.factor): r.tracks for r in t.itertuples()}
    assert got == {(250, "a"): True, (250, "b"): False, (250, "c"): True,
                   (1000, "a"): True, (1000, "b"): True, (1000, "c"): False}
    z = t.set_index(["n_seeds", "factor"]).z
    assert z[(1000, "a")] == pytest.approx(0.6 / 0.5 ** 0.5)
    s = tracking_summary(t).set_index(["n_seeds", "factor"])
    assert not s.loc[(1000, "c"), "tracks"] and s.loc[(1000, "c"), "not_on"] == "repose_angle"


def test_lengths_compare_relative_to_the_level_of_each_size():
    e = _effects([(2000, "cdt", "a", "pile_height", 0.02, 0.002), (250, "cdt", "a", "pile_height", 0.01, 0.001)])
    levels = {(2000, "pile_height"): 0.016, (250, "pile_height"): 0.008}  # the small pile is half as high
    assert not effect_tracking(e, "cdt", ["pile_height"]).tracks.iloc[0]
    t = effect_tracking(e, "cdt", ["pile_height"], relative=["pile_height"], levels=levels)
    assert t.tracks.iloc[0] and t.scaled.iloc[0] and t.z.iloc[0] == pytest.approx(0.0)


def test_bad_tables_are_named():
    e = _effects([(1000, "edem", "a", "repose_angle", 1.0, 0.1)])
    with pytest.raises(ValueError, match="reference size n_seeds=2000"):
        effect_tracking(e, "edem", ["repose_angle"])
    with pytest.raises(ValueError, match="models there"):
        effect_tracking(e, "cdt", ["repose_angle"])
    with pytest.raises(ValueError, match="lacks the columns"):
        effect_tracking(e.drop(columns="se_paired"), "edem", ["repose_angle"])
    with pytest.raises(ValueError, match="levels"):
        effect_tracking(_effects([(2000, "edem", "a", "pile_height", 1.0, 0.1)]), "edem", ["pile_height"],
                        relative=["pile_height"])
