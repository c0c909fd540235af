import numpy as np
import pytest



def test_oblique_law_interpolates_between_its_angles_and_holds_at_its_ends():
    """Bilinear between table points (a plane is reproduced exactly), held beyond the table."""
    from fab.absorption import ObliqueLaw

    th, d = np.array([0.0, 10.0, 20.0]), np.array([0.0, 5.0, 10.0, 20.0])
    plane = 1.0 + 0.01 * th[:, None] + 0.02 * d[None, :]
    law = ObliqueLaw(th, d, plane, 2 * plane)
    for theta, depth in [(3.0, 7.5), (15.0, 12.0), (0.0, 0.0), (20.0, 20.0)]:
        t, v = law.ratios(depth, theta)
        assert v == pytest.approx(1.0 + 0.01 * theta + 0.02 * depth)
        assert t == pytest.approx(2 * v)
    assert law.ratios(99.0, 45.0) == law.ratios(20.0, 20.0)
    for bad in (dict(theta_deg=[0.0]), dict(depth_mm=[5.0, 1.0, 2.0, 3.0]), dict(veil_ratio=np.ones((3, 3))),
                dict(transmit_ratio=-plane), dict(theta_deg=[1.0, 10.0, 20.0])):
        args = dict(theta_deg=th, depth_mm=d, veil_ratio=plane, transmit_ratio=plane) | bad
        with pytest.raises(ValueError):
            ObliqueLaw(**args)
