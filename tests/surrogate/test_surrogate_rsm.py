"""Quadratic RSM against Tao et al. (2023) Table 6 / Eq. 6 and against Montgomery's Example 11-1."""
import numpy as np
import pytest

from surrogate.coding import Factor
from surrogate.rsm import fit_quadratic, fit_quadratic_table, model_matrix

# Table 6 as printed: source -> (SS, df, MS, F, p).  Paper: A=S5, B=S6, C=S7.
TABLE6 = {
    "Model": (32.6, 9, 3.62, 27.81, 0.0001),
    "A": (8.72, 1, 8.72, 66.92, None), "B": (5.92, 1, 5.92, 45.43, 0.0003), "C": (8.38, 1, 8.38, 64.38, None),
    "B:C": (0.83, 1, 0.83, 6.36, 0.0397), "A:B": (0.15, 1, 0.15, 1.17, 0.3156), "A:C": (1.24, 1, 1.24, 9.55, 0.0176),
    "A^2": (3.04, 1, 3.04, 23.35, 0.0019), "B^2": (0.27, 1, 0.27, 2.07, 0.1938), "C^2": (3.84, 1, 3.84, 29.47, 0.0010),
    "Residual": (0.91, 7, 0.13, None, None), "Lack of Fit": (0.85, 3, 0.28, 17.63, 0.009),
    "Pure Error": (0.064, 4, 0.016, None, None), "Cor Total": (33.51, 16, None, None, None),
}
# Eq. 6 (coded): theta = 25.74 + 0.86 S6 + 1.02 S7 + 1.04 S5 + 0.45 S6S7 - 0.20 S5S6 + 0.56 S5S7 - 0.25 S6^2
#                        + 0.95 S7^2 + 0.85 S5^2
EQ6 = {"Intercept": 25.74, "A": 1.04, "B": 0.86, "C": 1.02, "A:B": -0.20, "A:C": 0.56, "B:C": 0.45,
       "A^2": 0.85, "B^2": -0.25, "C^2": 0.95}


def _close(x, printed):
    """x rounds to the printed value (within half a unit of the last printed digit, plus float slack)."""
    s = f"{printed}"
    dec = len(s.split(".")[1]) if "." in s else 0
    return abs(x - printed) <= 0.5 * 10 ** (-dec) + 1e-9


@pytest.mark.parametrize("source", list(TABLE6))
def test_table6_rows(bbd_model, source):
    row = bbd_model.anova.loc[source]
    for col, printed in zip(["ss", "df", "ms", "F", "p"], TABLE6[source]):
        if printed is None:
            continue
        assert _close(row[col], printed), (source, col, row[col], printed)


def test_table6_p_below_1e4(bbd_model):
    # printed "< 0.0001" for S5 and S7
    assert bbd_model.anova.loc["A", "p"] < 1e-4 and bbd_model.anova.loc["C", "p"] < 1e-4


def test_fit_statistics(bbd_model):
    assert round(bbd_model.r2, 4) == 0.9728
    assert round(bbd_model.adj_r2, 4) == 0.9378
    assert round(bbd_model.cv_percent, 2) == 1.36
    assert round(bbd_model.lack_of_fit["p"], 3) == 0.009  # significant: the paper does not say so
    # PRESS and adequate precision (not printed in the paper): recomputed by hand
    M = model_matrix(bbd_model.coded_runs)
    H = M @ np.linalg.inv(M.T @ M) @ M.T
    press = np.sum((bbd_model.resid / (1 - np.diag(H))) ** 2)
    assert bbd_model.press == pytest.approx(press)
    assert bbd_model.pred_r2 == pytest.approx(1 - press / np.sum((bbd_model.y - bbd_model.y.mean()) ** 2))
    mse = bbd_model.anova.loc["Residual", "ms"]
    assert bbd_model.adeq_precision == pytest.approx(np.ptp(bbd_model.fitted) / np.sqrt(10 * mse / 17))


@pytest.mark.parametrize("term", list(EQ6))
def test_eq6_coefficients(bbd_model, term):
    assert _close(bbd_model.params[term], EQ6[term]), (term, bbd_model.params[term])


def test_natural_coefficients_reproduce_predictions(bbd_model):
    rng = np.random.default_rng(3)
    v = np.column_stack([rng.uniform(f.low, f.high, 50) for f in bbd_model.factors])
    c = bbd_model.params_natural
    names = bbd_model.factor_names
    y = np.full(50, c["Intercept"])
    for i, a in enumerate(names):
        y += c[a] * v[:, i] + c[f"{a}^2"] * v[:, i] ** 2
        for j in range(i + 1, 3):
            y += c[f"{a}:{names[j]}"] * v[:, i] * v[:, j]
    np.testing.assert_allclose(bbd_model.predict(v), y, rtol=1e-10)
    assert np.all(bbd_model.bse_natural > 0)


def test_predict_vectorised_and_se(bbd_model):
    x = np.zeros((4, 5, 3))
    y, se = bbd_model.predict_coded(x, return_se=True)
    assert y.shape == se.shape == (4, 5)
    assert np.allclose(y, bbd_model.params["Intercept"])
    assert np.allclose(se, bbd_model.bse["Intercept"])  # SE of the mean at the centre = SE of b0
    np.testing.assert_allclose(bbd_model.predict(bbd_model.natural_runs), bbd_model.fitted, atol=1e-10)
    with pytest.raises(ValueError, match="last axis"):
        bbd_model.predict([0.3, 0.4])


def test_paper_optimum_prediction(bbd_model):
    assert round(float(bbd_model.predict([0.310, 0.424, 0.085])), 2) == 25.35


def test_canonical_saddle(bbd_model):
    c = bbd_model.canonical
    b0, b, B = bbd_model.quadratic_form()
    np.testing.assert_allclose(b + 2 * B @ c["stationary_coded"], 0, atol=1e-10)  # gradient vanishes
    assert c["kind"] == "saddle" and (c["eigenvalues"] > 0).sum() == 2


def test_bad_input():
    f = [Factor("a", 0, 1), Factor("b", 0, 1)]
    with pytest.raises(ValueError, match="too few runs"):
        fit_quadratic(np.random.rand(5, 2), np.random.rand(5), f)
    x = np.array([[0, 0], [1, 1], [0, 1], [1, 0]] * 3, float)  # 2^2 factorial: squares not estimable
    with pytest.raises(ValueError, match="singular"):
        fit_quadratic(x, np.random.rand(12), f)
    with pytest.raises(ValueError, match="not found"):
        fit_quadratic_table({"a": [1.0], "y": [1.0]}, f, "y")
    with pytest.raises(ValueError, match="non-numeric"):
        fit_quadratic_table({"a": [1.0, "x"], "b": [1, 2], "y": [1.0, 2]}, f, "y")
    with pytest.raises(ValueError, match="LOW must be < HIGH"):
        Factor("a", 1, 1)


# --- independent published dataset -------------------------------------------------------------
# Montgomery, Design and Analysis of Experiments (5th ed., 2001), Example 11-1 (also R rsm's ChemReact
# data without the block effect): CCD in time (min) and temperature (F), coded (v-85)/5, (v-175)/5.
# Published analysis (as validated in ReliaSoft's reliawiki "Central Composite Response Surface Method"):
# ANOVA Model SS 28.25 (5 df, F 79.85), A 7.92, B 2.12, A^2 13.18, B^2 6.97, AB 0.25 (F 3.53, p 0.1022),
# Residual 0.50 (7 df), Lack of fit 0.28 (3 df, F 1.78, p 0.2897), Pure error 0.21 (4 df), Total 28.74;
# natural equation Yield = -1430.52285 + 7.80749 time + 13.27053 temp - 0.05505 time^2 - 0.04005 temp^2
# + 0.01 time temp; maximum 80.21 at time 87 min, temperature 176.5 F.
MONTGOMERY = np.array([
    [80, 170, 76.5], [80, 180, 77.0], [90, 170, 78.0], [90, 180, 79.5],
    [85, 175, 79.9], [85, 175, 80.3], [85, 175, 80.0], [85, 175, 79.7], [85, 175, 79.8],
    [85 + 5 * 2 ** 0.5, 175, 78.4], [85 - 5 * 2 ** 0.5, 175, 75.6],
    [85, 175 + 5 * 2 ** 0.5, 78.5], [85, 175 - 5 * 2 ** 0.5, 77.0]])
# The axial points are printed as 92.07 / 77.93 / 182.07 / 167.93; the published ANOVA was computed with
# the exact rotatable axial distance sqrt(2) (with the rounded values F(Model) would be 79.67, not 79.85).


@pytest.fixture(scope="module")
def montgomery():
    f = [Factor("time", 80, 90, "min"), Factor("temp", 170, 180, "F")]
    return fit_quadratic(MONTGOMERY[:, :2], MONTGOMERY[:, 2], f, "yield")


def test_montgomery_anova(montgomery):
    a = montgomery.anova
    for src, ss in {"Model": 28.25, "A": 7.92, "B": 2.12, "A^2": 13.18, "B^2": 6.97, "A:B": 0.25,
                    "Residual": 0.50, "Lack of Fit": 0.28, "Pure Error": 0.21, "Cor Total": 28.74}.items():
        assert a.loc[src, "ss"] == pytest.approx(ss, abs=0.006), src
    assert a.loc["Model", "F"] == pytest.approx(79.85, abs=0.005)
    for src, F in {"A": 111.93, "B": 30.01, "A^2": 186.22, "B^2": 98.56}.items():
        assert a.loc[src, "F"] == pytest.approx(F, abs=0.005), src
    assert a.loc["A:B", "F"] == pytest.approx(3.53, abs=0.01) and a.loc["A:B", "p"] == pytest.approx(0.1022, abs=2e-4)
    assert montgomery.lack_of_fit["F"] == pytest.approx(1.78, abs=0.01)
    assert montgomery.lack_of_fit["p"] == pytest.approx(0.2897, abs=1e-3)
    assert (montgomery.lack_of_fit["df"], montgomery.pure_error["df"]) == (3, 4)


def test_montgomery_natural_equation(montgomery):
    c = montgomery.params_natural
    assert c["Intercept"] == pytest.approx(-1430.52285, rel=2e-4)
    assert c["time"] == pytest.approx(7.80749, rel=2e-4)
    assert c["temp"] == pytest.approx(13.27053, rel=2e-4)
    assert c["time^2"] == pytest.approx(-0.05505, rel=1e-3)
    assert c["temp^2"] == pytest.approx(-0.04005, rel=1e-3)
    assert c["time:temp"] == pytest.approx(0.01, rel=1e-3)


def test_montgomery_stationary_point(montgomery):
    c = montgomery.canonical
    assert c["kind"] == "maximum"
    assert c["stationary_natural"][0] == pytest.approx(87.0, abs=0.1)
    assert c["stationary_natural"][1] == pytest.approx(176.5, abs=0.1)
    assert c["predicted"] == pytest.approx(80.21, abs=0.01)


def test_canonical_ridge_threshold():
    # y = 10 + x1 - 2 x2^2 + 0.01 x1^2: nearly a rising ridge along x1.  The exact stationary point is far away
    # (x1 = -50); R rsm's default threshold (0.1 max|eigenvalue|) drops the tiny eigenvalue, reports a ridge and
    # the stationary point closest to the centre.
    from surrogate.rsm import canonical_analysis

    f = [Factor("a", -1, 1), Factor("b", -1, 1)]
    B = np.diag([0.01, -2.0])
    c = canonical_analysis(10.0, np.array([1.0, 0.0]), B, f)
    assert c["kind"] == "ridge" and c["n_ignored"] == 1
    np.testing.assert_allclose(c["stationary_coded"], [0, 0], atol=1e-12)
    np.testing.assert_allclose(c["stationary_coded_exact"], [-50, 0])
    e = canonical_analysis(10.0, np.array([1.0, 0.0]), B, f, threshold=0)
    assert e["kind"] == "saddle"
    np.testing.assert_allclose(e["stationary_coded"], [-50, 0])
    np.testing.assert_allclose(c["eigenvalues"], [0.01, -2.0])  # decreasing, as R prints them


def test_to_dataset(bbd_model, tmp_path):
    import xarray as xr

    ds = bbd_model.to_dataset()
    assert float(ds.coef_coded.sel(term="A:C")) == pytest.approx(0.5575)
    assert float(ds.anova_F.sel(source="Lack of Fit")) == pytest.approx(17.63, abs=0.005)
    assert ds.attrs["stationary_kind"] == "saddle"
    ds.to_netcdf(tmp_path / "m.nc")
    with xr.open_dataset(tmp_path / "m.nc") as back:
        assert back.attrs["r2"] == pytest.approx(bbd_model.r2)


# Box-Behnken example: Myers & Montgomery, Response Surface Methodology (2nd ed., 2002), Example 7.5, as
# validated in ReliaSoft's reliawiki "Box Behnken RSM": temperature 150/175/200, agitation 5/7.5/10,
# rate 15/20/25; published partial-SS ANOVA: Model 882.48 (9 df, F 9.57, p 0.0114), A 8 (0.78, 0.4174),
# B 55.12 (5.38, 0.0681), C 45.13 (4.40, 0.09), A^2 200.83 (19.59, 0.0069), B^2 12.98 (1.27, 0.3115),
# C^2 48.52 (4.73, 0.0816), AB 16.00 (1.56, 0.2668), AC 484.00 (47.22, 0.001), BC 12.25 (printed F 1.22 but
# 12.25 / 10.25 = 1.195; p 0.3241), Residual 51.25 (5 df, MS 10.25), Lack of fit 33.25 (3 df, F 1.23,
# p 0.4774), Pure error 18 (2 df), Cor total 933.73 (14 df).
BBD_EX_CODED = np.array([[-1, -1, 0], [1, -1, 0], [-1, 1, 0], [1, 1, 0], [-1, 0, -1], [1, 0, -1], [-1, 0, 1],
                         [1, 0, 1], [0, -1, -1], [0, 1, -1], [0, -1, 1], [0, 1, 1], [0, 0, 0], [0, 0, 0], [0, 0, 0]],
                        float)
BBD_EX_Y = np.array([53, 58, 59, 56, 64, 45, 35, 60, 59, 64, 53, 65, 65, 59, 62], float)


def test_box_behnken_published_example():
    from surrogate.coding import to_natural

    f = [Factor("temperature", 150, 200), Factor("agitation", 5, 10), Factor("rate", 15, 25)]
    m = fit_quadratic(to_natural(BBD_EX_CODED, f), BBD_EX_Y, f, "viscosity")
    a = m.anova
    pub = {"Model": (882.48, 9, 9.57, 0.0114), "A": (8.0, 1, 0.78, 0.4174), "B": (55.12, 1, 5.38, 0.0681),
           "C": (45.13, 1, 4.40, 0.09), "A^2": (200.83, 1, 19.59, 0.0069), "B^2": (12.98, 1, 1.27, 0.3115),
           "C^2": (48.52, 1, 4.73, 0.0816), "A:B": (16.00, 1, 1.56, 0.2668), "A:C": (484.00, 1, 47.22, 0.001),
           "B:C": (12.25, 1, None, 0.3241), "Lack of Fit": (33.25, 3, 1.23, 0.4774)}
    for src, (ss, df, F, p) in pub.items():
        assert a.loc[src, "ss"] == pytest.approx(ss, abs=0.006), src
        assert a.loc[src, "df"] == df, src
        if F is not None:
            assert a.loc[src, "F"] == pytest.approx(F, abs=0.006), src
        assert a.loc[src, "p"] == pytest.approx(p, abs=6e-5 if len(str(p)) > 5 else 6e-3), src
    assert a.loc["B:C", "F"] == pytest.approx(12.25 / 10.25)  # the printed 1.22 is inconsistent with its SS/MS
    for src, (ss, df) in {"Residual": (51.25, 5), "Pure Error": (18.0, 2), "Cor Total": (933.73, 14)}.items():
        assert a.loc[src, "ss"] == pytest.approx(ss, abs=0.006) and a.loc[src, "df"] == df
