import numpy as np
import pytest
from scipy import integrate, stats

from mvpose.errors import MvposeError
from mvpose.models.selection_pdfs import LOGNORMAL, NORMAL, SelectionPdfs, fit_best


def test_fit_recovers_known_distributions_and_picks_the_family():
    rng = np.random.default_rng(0)
    ln = rng.lognormal(mean=1.0, sigma=0.4, size=20000)
    fam, mu, sigma, _ = fit_best(ln)
    assert fam == LOGNORMAL and mu == pytest.approx(1.0, abs=0.02) and sigma == pytest.approx(0.4, rel=0.03)
    # A symmetric, slightly left-tailed histogram (a salient exemplar's s⁻) is better fitted by a normal.
    nm = 12.0 - rng.gamma(20.0, 0.1, size=20000)
    assert fit_best(nm)[0] == NORMAL


def test_log_pdfs_match_scipy_and_integrate_to_one():
    rng = np.random.default_rng(1)
    pos = rng.lognormal(0.5, 0.3, 5000)
    neg = np.concatenate([rng.normal(8.0, 1.0, 3000), rng.lognormal(1.5, 0.5, 3000)])
    anc = np.repeat([0, 1], 3000)
    pdfs = SelectionPdfs.fit(pos, neg, anc, n_first_level=3, min_count=100)
    x = np.linspace(0.1, 20, 50)
    _, mu, sigma = pdfs.positive
    np.testing.assert_allclose(pdfs.log_pdf_positive(x), stats.lognorm(s=sigma, scale=np.exp(mu)).logpdf(x), rtol=1e-9)
    assert pdfs.negative[0, 0] == NORMAL and pdfs.negative[1, 0] == LOGNORMAL
    assert pdfs.counts.tolist() == [3000, 3000, 0]  # ancestor 2 had no data: pooled fit
    for a in range(3):
        total, _ = integrate.quad(lambda o, a=a: np.exp(pdfs.log_pdf_negative(np.array([o]), a))[0], 0, 60, limit=200)
        assert total == pytest.approx(1.0, abs=0.02)


def test_negative_pdf_per_ancestor_matches_scipy_elementwise():
    """Mixed ancestors in any order and shape: each observation gets its own ancestor's PDF (scipy, one by one)."""
    rng = np.random.default_rng(3)
    neg = np.concatenate([rng.normal(8.0, 1.0, 3000), rng.lognormal(1.5, 0.5, 3000), rng.normal(5.0, 2.0, 3000)])
    pdfs = SelectionPdfs.fit(rng.lognormal(0.5, 0.3, 5000), neg, np.repeat([0, 1, 2], 3000), 4, min_count=100)
    obs = np.r_[rng.uniform(0.0, 15.0, 997), 0.0, 0.0, 3.0].reshape(20, 50)
    anc = rng.integers(0, 4, obs.shape)
    got = pdfs.log_pdf_negative(obs, anc)
    assert got.shape == obs.shape
    for o, a, g in zip(obs.ravel(), anc.ravel(), got.ravel(), strict=True):
        fam, p0, p1 = pdfs.negative[a]
        if fam == NORMAL:
            want = stats.norm(p0, p1).logpdf(o)
        else:
            want = stats.lognorm(s=p1, scale=np.exp(p0)).logpdf(o) if o > 0 else np.log(1e-300)
        assert g == pytest.approx(want, rel=1e-9, abs=1e-9)


def test_posterior_of_eq6_matches_direct_evaluation_and_round_trips():
    rng = np.random.default_rng(2)
    pdfs = SelectionPdfs.fit(rng.lognormal(0.5, 0.3, 500), rng.normal(8, 1, 500), np.zeros(500, int), 1, min_count=10)
    obs, ns, n_all = np.array([1.5, 6.0]), np.array([20, 300]), 10000
    p_pos = np.exp(pdfs.log_pdf_positive(obs))
    p_neg = np.exp(pdfs.log_pdf_negative(obs, 0))
    direct = p_pos / (p_pos * ns + p_neg * (n_all - ns))
    np.testing.assert_allclose(np.exp(pdfs.log_posterior(obs, 0, ns, n_all)), direct, rtol=1e-9)
    back = SelectionPdfs.from_arrays(pdfs.to_arrays())
    np.testing.assert_array_equal(back.negative, pdfs.negative)
    assert back.n_positive == 500


def test_too_little_data_is_a_clear_error():
    with pytest.raises(MvposeError, match="too few training observations"):
        SelectionPdfs.fit([1.0] * 5, [2.0] * 100, [0] * 100, 1)
