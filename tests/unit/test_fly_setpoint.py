"""The command mapper: units, signs, thrust inverse, clamps, and the exact bytes on the wire."""

import math
import struct

import numpy as np
import pytest

pytest.importorskip("cflib")

from repro.fly.setpoint import Limits, Setpoint, ThrustMap, commander_payload, to_setpoint  # noqa: E402

G = 9.81
TRIMMED = ThrustMap(mass_kg=0.034, coeffs=(0.0, 0.05, 0.7), hover_trim=47000)


def test_payload_bytes_are_the_ieee_encoding_written_out_by_hand():
    # 5.0 = 0x40A00000, -10.0 = 0xC1200000, 2.0 = 0x40000000 (IEEE 754 single), 43000 = 0xA7F8; little endian.
    sp = Setpoint(roll_deg=5.0, pitch_deg=10.0, yawrate_dps=2.0, thrust=43000)
    assert commander_payload(sp) == bytes.fromhex("0000a040" "000020c1" "00000040" "f8a7")


def test_payload_equals_what_cflibs_commander_sends():
    from cflib.crazyflie.commander import Commander

    sent = []

    class FakeCf:  # only what Commander.send_setpoint touches
        def send_packet(self, pk):
            sent.append(pk)

    sp = Setpoint(-3.25, 7.5, -12.0, 51234)
    Commander(FakeCf()).send_setpoint(sp.roll_deg, sp.pitch_deg, sp.yawrate_dps, sp.thrust)
    (pk,) = sent
    assert (pk.port, pk.channel) == (3, 0)
    assert bytes(pk.data) == commander_payload(sp)
    # and the pitch on the wire is the negated cflib argument
    assert struct.unpack("<fffH", bytes(pk.data))[1] == -7.5


def test_signs_units_and_hover_trim():
    u = [G, 0.1, 0.2, 0.05]
    sp = to_setpoint(u, TRIMMED, Limits(), yaw_rate_sign=-1.0, g=G)
    assert sp.roll_deg == pytest.approx(math.degrees(0.1), abs=1e-12)
    assert sp.pitch_deg == pytest.approx(math.degrees(0.2), abs=1e-12)   # positive = nose down = +x
    assert sp.yawrate_dps == pytest.approx(-math.degrees(0.05), abs=1e-12)
    assert sp.thrust == 47000  # T = g is the measured hover trim exactly


@pytest.mark.parametrize("tmap", [TRIMMED, ThrustMap(), ThrustMap(coeffs=(0.01, 0.3, 0.0))])
@pytest.mark.parametrize("accel", [5.0, 9.81, 14.0])
def test_thrust_inverse_reproduces_the_requested_force(tmap, accel):
    # Oracle: evaluate the fit polynomial at the returned command, independently of the solve.
    c = tmap.command(accel, G)
    a0, a1, a2 = tmap.coeffs
    x = c / 65535
    force = a0 + a1 * x + a2 * x * x
    wanted = accel * tmap.mass_kg if tmap.hover_trim is None else accel * float(tmap.force(tmap.hover_trim)) / G
    assert force == pytest.approx(wanted, rel=1e-12)  # closed-form root: only rounding error
    assert tmap.accel(c, G) == pytest.approx(accel, rel=1e-12)


def test_clamps_and_zero_thrust():
    lim = Limits(max_tilt_deg=20.0, max_yaw_rate_dps=30.0, thrust_min=10001, thrust_max=60000)
    big = to_setpoint([100.0, 1.0, -1.0, 5.0], TRIMMED, lim, yaw_rate_sign=1.0, g=G)
    assert (big.roll_deg, big.pitch_deg, big.yawrate_dps, big.thrust) == (20.0, -20.0, 30.0, 60000)
    assert to_setpoint([0.01, 0, 0, 0], TRIMMED, lim, yaw_rate_sign=1.0, g=G).thrust == 10001
    for bad in (0.0, -1.0, float("nan")):
        assert to_setpoint([bad, 0, 0, 0], TRIMMED, lim, yaw_rate_sign=1.0, g=G).thrust == 0
    dry = to_setpoint([G, 0.1, 0.0, 0.0], TRIMMED, lim, yaw_rate_sign=1.0, g=G, zero_thrust=True)
    assert dry.thrust == 0 and dry.roll_deg == pytest.approx(math.degrees(0.1))
    nan_angles = to_setpoint([G, np.nan, np.inf, np.nan], TRIMMED, lim, yaw_rate_sign=1.0, g=G)
    assert (nan_angles.roll_deg, nan_angles.pitch_deg, nan_angles.yawrate_dps) == (0.0, 0.0, 0.0)
