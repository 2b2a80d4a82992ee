"""The air-to-ground channel of docs/model.md section 2 against values worked out by hand.

Worked example (used by every test below): a user 150 m from its cluster centre, a
drone at H = 200 m, so a 3-4-5 triangle:

    d      = sqrt(150^2 + 200^2)                    = 250 m
    theta  = degrees(arcsin(200 / 250)) = asin(0.8) = 53.130102 deg
    beta   = 1 / (1 + 12.08 exp(-0.11 (53.130102 - 12.08)))
           = 1 / (1 + 12.08 exp(-4.515611))
           = 1 / (1 + 12.08 * 0.010938012)          = 1 / 1.132131 = 0.883290
    FSPL   = 20 log10(4 pi 2e9 250 / 299792458)
           = 20 log10(20958.450)                    = 86.427183 dB
    P / (N0 B) = 0.1 W / (1e-20 W/Hz * 1e6 Hz)      = 1e13      (20 dBm, -170 dBm/Hz, 1 MHz)

At the mean shadowing (s_LoS = 1.6 dB, s_NLoS = 23 dB): h_LoS = 88.027183 dB,
h_NLoS = 109.427183 dB.

paper convention (kappa = 20):
    snr_LoS  = 1e13 / 10^(88.027183 / 20)  = 1e13 / 25197.5  = 3.968632e8
    snr_NLoS = 1e13 / 10^(109.427183 / 20) = 1e13 / 296046   = 3.377854e7
    rate     = 0.883290 * 1e6 log2(1 + 3.968632e8) + 0.116710 * 1e6 log2(1 + 3.377854e7)
             = 0.883290 * 28.564067e6 + 0.116710 * 25.009604e6 = 28.149225e6 bit/s
physical convention (kappa = 10):
    snr_LoS  = 1e13 / 10^8.8027183  = 15750.04
    snr_NLoS = 1e13 / 10^10.9427183 = 114.0990
    rate     = 0.883290 * 13.943159e6 + 0.116710 * 6.846731e6 = 13.114934e6 bit/s

And straight above the centre (horizontal 0, H = 200 m): d = 200, theta = 90 deg,
beta = 1 / (1 + 12.08 exp(-0.11 * 77.92)) = 1 / (1 + 12.08 * 1.894851e-4) = 0.997716,
FSPL = 20 log10(16766.760) = 84.488983 dB; paper rate 28.877877e6, physical 14.570766e6.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavmeta.config import ChannelConfig, channel_constants, load_config
from uavmeta.scenario.channel import (
    free_space_loss_db,
    link_rate,
    los_probability,
    sample_shadowing,
    user_rates,
)

PAPER = ChannelConfig(convention="paper")
PHYSICAL = ChannelConfig(convention="physical")
RTOL = 2e-6  # float32 evaluation of values with 7 significant digits


def test_constants_of_both_conventions():
    # 20 dBm = 10^((20 - 30) / 10) W = 0.1 W; -170 dBm/Hz = 10^(-200/10) = 1e-20 W/Hz.
    paper = channel_constants(PAPER)
    assert paper["kappa"] == 20.0
    assert (paper["sigma_los_db"], paper["sigma_nlos_db"]) == (8.41, 33.78)
    assert paper["tx_power_w"] == pytest.approx(0.1, rel=1e-12)
    assert paper["noise_w_per_hz"] == pytest.approx(1e-20, rel=1e-12)
    physical = channel_constants(PHYSICAL)
    assert physical["kappa"] == 10.0
    assert (physical["sigma_los_db"], physical["sigma_nlos_db"]) == (2.9, 5.81)


def test_free_space_loss_by_hand():
    # 20 log10(4 pi 2e9 250 / c) = 20 log10(20958.450) = 86.427183 dB
    assert float(free_space_loss_db(jnp.float32(250.0), 2e9)) == pytest.approx(86.427183, abs=2e-5)
    # Doubling the distance adds 20 log10(2) = 6.0206 dB.
    gap = free_space_loss_db(jnp.float32(500.0), 2e9) - free_space_loss_db(jnp.float32(250.0), 2e9)
    assert float(gap) == pytest.approx(6.0206, abs=1e-4)


def test_los_probability_by_hand():
    # theta = 53.130102: 1 / (1 + 12.08 * 0.010938012) = 0.883290
    assert float(los_probability(jnp.float32(53.130102), 12.08, 0.11)) == pytest.approx(
        0.883290, abs=2e-6
    )
    # theta = a = 12.08: exp(0) = 1, so 1 / (1 + 12.08) = 0.0764526
    assert float(los_probability(jnp.float32(12.08), 12.08, 0.11)) == pytest.approx(
        1 / 13.08, rel=1e-6
    )
    # Monotone in the elevation.
    theta = jnp.linspace(0.0, 90.0, 91)
    assert bool(jnp.all(jnp.diff(los_probability(theta, 12.08, 0.11)) > 0))


@pytest.mark.parametrize(
    ("horizontal", "channel", "want"),
    [
        (150.0, PAPER, 28.149225e6),
        (150.0, PHYSICAL, 13.114934e6),
        (0.0, PAPER, 28.877877e6),
        (0.0, PHYSICAL, 14.570766e6),
    ],
)
def test_link_rate_by_hand(horizontal, channel, want):
    got = link_rate(
        jnp.float32(horizontal), jnp.float32(200.0), jnp.float32(1.6), jnp.float32(23.0), channel
    )
    assert float(got) == pytest.approx(want, rel=RTOL)


def test_link_rate_los_and_nlos_terms_separately():
    # With equal shadowing in both states the rate is B log2(1 + snr) whatever beta is:
    # s = 1.6 dB, paper: 1e6 log2(1 + 3.968632e8) = 28.564067e6 bit/s.
    got = link_rate(
        jnp.float32(150.0), jnp.float32(200.0), jnp.float32(1.6), jnp.float32(1.6), PAPER
    )
    assert float(got) == pytest.approx(28.564067e6, rel=RTOL)
    # s = 23 dB, physical: 1e6 log2(1 + 114.0990) = 6.846731e6 bit/s.
    got = link_rate(
        jnp.float32(150.0), jnp.float32(200.0), jnp.float32(23.0), jnp.float32(23.0), PHYSICAL
    )
    assert float(got) == pytest.approx(6.846731e6, rel=RTOL)


def test_more_shadowing_lowers_the_rate():
    s = jnp.linspace(-10.0, 60.0, 15)
    rates = link_rate(jnp.float32(150.0), jnp.float32(200.0), s, s, PAPER)
    assert bool(jnp.all(jnp.diff(rates) < 0))


def test_user_rates_table_uses_distance_to_own_centre():
    # Two clusters; user 0 is 150 m from centre 0, user 1 sits on centre 1; drones at
    # 200 and 220 m. Row 0, column 0 is the worked example above.
    clusters = jnp.array([[1000.0, 0.0], [0.0, -3000.0]])
    user_xy = jnp.array([[1000.0, 150.0], [0.0, -3000.0]])
    user_cluster = jnp.array([0, 1])
    altitudes = jnp.array([200.0, 220.0])
    s_los = jnp.full((2, 2), 1.6)
    s_nlos = jnp.full((2, 2), 23.0)
    table = user_rates(user_xy, user_cluster, clusters, altitudes, s_los, s_nlos, PAPER)
    assert table.shape == (2, 2)
    assert float(table[0, 0]) == pytest.approx(28.149225e6, rel=RTOL)
    assert float(table[1, 0]) == pytest.approx(28.877877e6, rel=RTOL)
    want = link_rate(jnp.float32(150.0), jnp.float32(220.0), 1.6, 23.0, PAPER)
    assert float(table[0, 1]) == pytest.approx(float(want), rel=1e-6)


@pytest.mark.parametrize("channel", [PAPER, PHYSICAL])
def test_shadowing_moments(channel):
    k = channel_constants(channel)
    s_los, s_nlos = sample_shadowing(jax.random.key(0), (200, 100), channel)
    assert s_los.shape == s_nlos.shape == (200, 100)
    # 20000 draws: the standard error of the mean is sigma / 141, of the std ~ sigma / 200.
    for draws, mu, sigma in (
        (s_los, channel.mu_los_db, k["sigma_los_db"]),
        (s_nlos, channel.mu_nlos_db, k["sigma_nlos_db"]),
    ):
        x = np.asarray(draws, np.float64)
        assert abs(x.mean() - mu) < 5 * sigma / math.sqrt(x.size)
        assert abs(x.std() / sigma - 1.0) < 0.03
    # The two states are drawn independently.
    corr = np.corrcoef(np.ravel(s_los), np.ravel(s_nlos))[0, 1]
    assert abs(corr) < 0.05


def test_preset_conventions_reach_the_channel():
    assert load_config("paper").channel.convention == "paper"
    assert load_config("physical").channel.convention == "physical"
