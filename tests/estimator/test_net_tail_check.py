"""scripts/net_tail_check.py: the tail shares it prints."""
from __future__ import annotations

import numpy as np
from script_module import load_script


def test_tail_shares_of_one_outlier_among_equal_errors():
    module = load_script("net_tail_check")
    squared = np.ones(1000)
    squared[17] = 1000.0                                   # one spot carries half the squared error
    (q, share, rest), *_ = module.tail_shares(squared, (0.001, 0.01))
    assert q == 0.001 and np.isclose(share, 1000 / 1999) and rest == 1.0
    q, share, rest = module.tail_shares(squared, (0.01,))[0]
    assert np.isclose(share, (1000 + 9) / 1999) and rest == 1.0


def test_an_unknown_estimator_to_compare_is_refused_in_one_line_before_any_data_is_read(tmp_path, capsys):
    module = load_script("net_tail_check")
    assert module.main(["--data", str(tmp_path / "absent"), "--compare", "mle,no-such-estimator"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("net_tail_check:") and "no-such-estimator" in err and "\n" not in err


def test_radial_components_split_the_error_along_and_across_the_offset():
    """An error along the offset is all radial (positive outwards), one across it all tangential, and the
    split keeps the error's length (tangential positive counter-clockwise); a zero offset falls back to the
    x and y axes."""
    module = load_script("net_tail_check")
    offset = np.array([[3.0, 4.0], [3.0, 4.0], [-2.0, 0.0], [0.0, 0.0]])
    err = np.array([[0.6, 0.8], [-0.8, 0.6], [0.5, 0.0], [0.1, -0.2]])
    radial, tangential = module.radial_components(err, offset)
    np.testing.assert_allclose(radial, [1.0, 0.0, -0.5, 0.1], atol=1e-15)
    np.testing.assert_allclose(tangential, [0.0, 1.0, 0.0, -0.2], atol=1e-15)
    np.testing.assert_allclose(radial ** 2 + tangential ** 2, (err ** 2).sum(axis=1), rtol=1e-14)
