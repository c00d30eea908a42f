"""PB screening against Tao et al. (2023) Table 3; steepest ascent against Table 4; paper data loaders."""
import numpy as np
import pytest

from surrogate import paper_data
from surrogate.ascent import ascent_table, bracket_levels
from surrogate.screening import analyze_pb, analyze_pb_table

# Table 3 as printed: factor -> (SS, F, p)
TABLE3 = {
    "poisson_ratio": (1.18, 0.73, 0.4564), "density": (0.55, 0.34, 0.6022), "youngs_modulus": (8.57, 5.29, 0.105),
    "restitution_pp": (1.69, 1.04, 0.3825), "friction_pw": (25.23, 15.58, 0.029),
    "friction_pp": (134.54, 83.06, 0.0028), "rolling_friction_pp": (69.70, 43.03, 0.0072),
    "restitution_pw": (1.54, 0.95, 0.4013),
    "rolling_friction_pw": (3.06, 1.89, 0.263), "dummy_1": (4.44, 2.74, 0.1963), "dummy_2": (2.54, 1.57, 0.2993),
}
# Table 4 printed relative errors (%) against 25.34 deg
TABLE4_RE = [13.97, 4.70, 1.30, 3.10, 24.60, 36.90]


@pytest.fixture(scope="module")
def pb():
    f = paper_data.factors_from_levels(paper_data.pb_levels_used())
    return analyze_pb_table(paper_data.load_table2_pb(), f, "repose_angle")


@pytest.mark.parametrize("name", list(TABLE3))
def test_table3(pb, name):
    ss, F, p = TABLE3[name]
    e = pb.effects.loc[name]
    assert e["ss"] == pytest.approx(ss, abs=0.005 + 1e-9)
    assert e["F"] == pytest.approx(F, abs=0.005 + 1e-9)
    dec = len(str(p).split(".")[1])
    assert e["p"] == pytest.approx(p, abs=0.5 * 10 ** -dec + 1e-9)
    assert pb.anova.loc[name, "df"] == 1


def test_screening_conclusions(pb):
    assert pb.significant == ["friction_pp", "rolling_friction_pp", "friction_pw"]
    assert list(pb.effects.sort_values("rank").index[:3]) == ["friction_pp", "rolling_friction_pp", "friction_pw"]
    assert pb.anova.loc["Residual", "df"] == 3  # curvature pooled into the residual, as in Table 3
    np.testing.assert_allclose(pb.effects["ss"].sum() + pb.anova.loc["Residual", "ss"], pb.anova.loc["Cor Total", "ss"])


def test_curvature(pb):
    c = pb.curvature
    y = paper_data.load_table2_pb()["repose_angle"].values
    centre = y[[1, 7, 13]]
    fact = np.delete(y, [1, 7, 13])
    ss = 12 * 3 * (fact.mean() - centre.mean()) ** 2 / 15
    assert c["ss"] == pytest.approx(ss)
    ms_pe = np.var(centre, ddof=1)
    assert c["F"] == pytest.approx(ss / ms_pe) and c["df_residual"] == 2
    assert c["p"] > 0.9  # no curvature
    sep = analyze_pb_table(paper_data.load_table2_pb(), pb.factors, "repose_angle", curvature="separate")
    assert sep.anova.loc["Residual", "df"] == 2 and "Curvature" in sep.anova.index
    assert sep.anova.loc["Curvature", "F"] == pytest.approx(c["F"])


def test_table1_levels_do_not_fit_table2():
    f1 = paper_data.factors_from_levels(paper_data.load_table1())
    with pytest.raises(ValueError, match="restitution_pp"):
        analyze_pb_table(paper_data.load_table2_pb(), f1, "repose_angle")
    lv = paper_data.pb_levels_used()
    assert list(lv.factor.values[lv.differs.values]) == ["restitution_pp", "rolling_friction_pw"]
    assert float(lv.low.sel(factor="restitution_pp")) == 0.05
    assert float(lv.low_table1.sel(factor="restitution_pp")) == 0.10
    assert float(lv.high.sel(factor="rolling_friction_pw")) == 0.20


def test_screening_bad_input(pb):
    from surrogate.coding import Factor

    X = pb.coded_runs.copy()
    y = pb.y
    fc = [Factor(f.name, -1, 1) for f in pb.factors]
    with pytest.raises(ValueError, match="too few factorial runs"):
        analyze_pb(X[:5], y[:5], fc)
    X2 = X.copy()
    X2[:, 1] = X2[:, 0]
    with pytest.raises(ValueError, match="singular"):
        analyze_pb(X2, y, fc)
    X3 = X.copy()
    X3[0, 0] = 0.5
    with pytest.raises(ValueError, match="run 1"):
        analyze_pb(X3, y, fc)


def test_loaders_have_units_and_source():
    for ds in (paper_data.load_table2_pb(), paper_data.load_table4_ascent(), paper_data.load_table5_bbd()):
        assert "Tao et al. (2023)" in ds.attrs["source"] and "run" in ds.dims
        assert ds["repose_angle"].attrs["units"] == "degree"
        assert ds["friction_pw"].attrs["symbol"] == "S5"
    t2 = paper_data.load_table2_pb()
    assert t2.sizes["run"] == 15 and t2["youngs_modulus"].attrs["units"] == "MPa"
    assert paper_data.load_table5_bbd().sizes["run"] == 17
    t1 = paper_data.load_table1()
    assert list(t1.symbol.values) == [f"S{i}" for i in range(1, 12)]
    assert [paper_data.PARAMETER_SYMBOLS[s] for s in t1.symbol.values] == list(t1.factor.values)


def test_table4_relative_errors():
    names = ["friction_pw", "friction_pp", "rolling_friction_pp"]
    t = ascent_table(paper_data.load_table4_ascent(), names, "repose_angle", 25.34)
    re = t["relative_error_percent"].to_numpy()
    # runs 1, 2 match to the printed 2 decimals; runs 3-6 as printed are rounded to 1 decimal
    np.testing.assert_allclose(re[:2], TABLE4_RE[:2], atol=0.005)
    np.testing.assert_allclose(re[2:], TABLE4_RE[2:], atol=0.05)
    assert round(re[2], 2) == 1.26  # printed 1.30
    assert t["best"].to_numpy().nonzero()[0].tolist() == [2]  # run 3, as in the paper
    f = bracket_levels(t, names)
    assert [(x.low, x.high) for x in f] == [(0.30, 0.34), (0.36, 0.48), (0.074, 0.122)]  # Table 5 levels


# --- independent published dataset -------------------------------------------------------------
# Montgomery, Design and Analysis of Experiments (9th ed., 2017), Problem 11.1 (oxygen purity), solved with
# Design-Expert in the book's solutions manual: 2^2 factorial + 4 centre points, "ANOVA for Selected
# Factorial Model [Partial sum of squares]" with a curvature term: Model 3.14 (2 df, F 26.17, p 0.0050),
# A 2.89 (F 48.17, p 0.0023), B 0.25 (F 4.17, p 0.1108), Curvature 0.080 (F 1.33, p 0.3125), Residual 0.24
# (4 df), Lack of Fit 0.040 (1 df, F 0.60, p 0.4950), Pure Error 0.20 (3 df), Cor Total 3.46 (7 df);
# Std. dev. 0.24, Mean 84.10, C.V. 0.29 %, R^2 0.9290, adj. 0.8935, pred. 0.7123, Adeq precision 12.702;
# coefficients 84.00, A 0.85, B 0.25, Center Point 0.20 (SE 0.12, 0.12, 0.12, 0.17);
# actual factors: Purity = 118.40000 + 0.17000 Temperature + 2.5 Pressure Ratio.
PURITY_X = np.array([[-225, 1.1], [-225, 1.3], [-215, 1.1], [-215, 1.3]] + [[-220, 1.2]] * 4, float)
PURITY_Y = np.array([82.8, 83.5, 84.7, 85.0, 84.1, 84.5, 83.9, 84.3])


def test_design_expert_curvature_example():
    from surrogate.coding import Factor

    f = [Factor("temperature", -225, -215, "degC"), Factor("pressure_ratio", 1.1, 1.3)]
    r = analyze_pb(PURITY_X, PURITY_Y, f, response="purity", curvature="separate")
    a = r.anova
    expected = {"Model": (3.14, 2, 26.17, 0.0050), "temperature": (2.89, 1, 48.17, 0.0023),
                "pressure_ratio": (0.25, 1, 4.17, 0.1108), "Curvature": (0.080, 1, 1.33, 0.3125),
                "Lack of Fit": (0.040, 1, 0.60, 0.4950)}
    for src, (ss, df, F, p) in expected.items():
        assert a.loc[src, "ss"] == pytest.approx(ss, abs=0.005), src
        assert a.loc[src, "df"] == df
        assert a.loc[src, "F"] == pytest.approx(F, abs=0.005), src
        assert a.loc[src, "p"] == pytest.approx(p, abs=5e-5), src
    assert (a.loc["Residual", "df"], a.loc["Pure Error", "df"], a.loc["Cor Total", "df"]) == (4, 3, 7)
    assert a.loc["Residual", "ss"] == pytest.approx(0.24) and a.loc["Pure Error", "ss"] == pytest.approx(0.20)
    assert r.curvature["F"] == pytest.approx(1.33, abs=0.005) and r.curvature["coef"] == pytest.approx(0.20)
    assert round(r.r2, 4) == 0.9290 and round(r.adj_r2, 4) == 0.8935 and round(r.pred_r2, 4) == 0.7123
    assert round(r.adeq_precision, 3) == 12.702 and round(r.cv_percent, 2) == 0.29 and round(r.mean, 2) == 84.10
    np.testing.assert_allclose(r.params.to_numpy(), [84.00, 0.85, 0.25], atol=1e-9)
    np.testing.assert_allclose(r.effects["coef_se"], 0.12, atol=0.005)
    np.testing.assert_allclose(r.params_natural.to_numpy(), [118.4, 0.17, 2.5], atol=1e-9)


def test_screening_to_dataset(pb, tmp_path):
    ds = pb.to_dataset()
    assert float(ds.F.sel(factor="friction_pp")) == pytest.approx(83.06, abs=0.005)
    assert int(ds["rank"].sel(factor="friction_pp")) == 1
    ds.to_netcdf(tmp_path / "pb.nc")
