"""ModuleBus (pyserial) against the module emulator behind a real pseudo-terminal."""

import math
import subprocess
import sys
import time

import pytest

from vsa_cubebot_control.errors import DeviceError, InputError
from vsa_cubebot_control.vsa import protocol
from vsa_cubebot_control.vsa.bus import ModuleBus
from vsa_cubebot_control.vsa.emulator import ModuleEmulator

A, K = 6.7328, 0.0222
TICK = math.pi / 16384
pytestmark = pytest.mark.integration
LOAD = 0.4  # Nm on every shaft


@pytest.fixture
def emu():
    with ModuleEmulator([1, 2, 3, 4], load=LOAD) as emulator:
        yield emulator


@pytest.fixture
def bus(emu):
    with ModuleBus(emu.port, timeout=0.05, retries=2) as b:
        yield b


def _loaded_shaft(eq, preset, tau):
    # symmetric springs: tau = 2 k sinh(a d) cosh(a p)
    return eq + math.asinh(tau / (2 * K * math.cosh(A * preset))) / A


def test_scan_info_and_activation(emu, bus):
    assert bus.scan(range(1, 9)) == [1, 2, 3, 4]
    info = bus.get_info(3)
    assert 'ID: 3' in info and '4000' in info
    assert bus.get_activate(2) is False
    bus.activate(2, True)
    assert bus.get_activate(2) is True and bus.get_activate(1) is False
    assert bus._serial.baudrate == 2_000_000


def test_set_inputs_then_measurements_are_consistent_with_the_elastic_model(emu, bus):
    bus.activate(1)
    bus.set_inputs(1, 0.9, -0.1)  # eq 0.4, preset 0.5
    m = bus.get_measurements(1)
    assert (m.motor_1, m.motor_2) == (pytest.approx(0.9, abs=TICK), pytest.approx(-0.1, abs=TICK))
    assert m.shaft == pytest.approx(_loaded_shaft(0.4, 0.5, LOAD), abs=1.5 * TICK)
    assert bus.get_inputs(1) == (pytest.approx(0.9, abs=TICK), pytest.approx(-0.1, abs=TICK))
    both = bus.get_curr_and_meas(1)
    assert (both.motor_1, both.motor_2, both.shaft) == (m.motor_1, m.motor_2, m.shaft)
    c1, c2 = bus.get_currents(1)
    assert (c1, c2) == (both.current_1, both.current_2)
    assert abs(c1) <= 1.5 and abs(c2) <= 1.5 and c1 * c2 < 0  # antagonistic springs pull opposite ways


def test_set_pos_stiff_places_the_motors_at_eq_plus_minus_preset(emu, bus):
    bus.activate(4)
    bus.set_pos_stiff(4, -0.3, 0.6)
    m = bus.get_measurements(4)
    assert m.motor_1 == pytest.approx(0.3, abs=TICK) and m.motor_2 == pytest.approx(-0.9, abs=TICK)
    assert m.shaft == pytest.approx(_loaded_shaft(-0.3, 0.6, LOAD), abs=1.5 * TICK)


def test_inactive_motors_do_not_move(emu, bus):
    bus.set_inputs(2, 0.5, 0.1)
    m = bus.get_measurements(2)
    assert m.motor_1 == 0.0 and m.motor_2 == 0.0


def test_motors_track_with_a_lag():
    with ModuleEmulator([1], time_constant=0.1) as emu, ModuleBus(emu.port) as bus:
        bus.activate(1)
        bus.set_inputs(1, 0.5, -0.5)
        early = bus.get_measurements(1).motor_1
        time.sleep(0.6)
        late = bus.get_measurements(1).motor_1
        assert 0.0 <= early < 0.45 and late == pytest.approx(0.5, abs=0.01)


def test_corrupted_split_and_garbled_replies_are_recovered(emu, bus):
    emu.corrupt_replies = 2
    assert bus.ping(1)
    assert bus.decoder.stats.checksum_errors == 2 and bus.attempts_failed == 2
    emu.corrupt_data_replies = 1
    assert bus.get_measurements(1).motor_1 == 0.0  # a flipped data bit is caught by the checksum
    assert bus.decoder.stats.checksum_errors == 3
    emu.split_replies = True
    assert bus.get_measurements(1).motor_1 == 0.0
    emu.split_replies = False
    emu.garbage_before_replies = b'\x00\xff::\x01\xf0\x84noise:'
    assert bus.get_measurements(1).motor_1 == 0.0
    emu.garbage_before_replies = b''
    emu.inject(b'::\x09\x02\x00\x00')  # a stray frame from another module, left in the input buffer
    assert bus.ping(2)


def test_wrong_checksums_every_time_is_a_clear_error(emu, bus):
    emu.corrupt_replies = 100
    with pytest.raises(DeviceError, match=r'module 1 did not answer PING \(3 attempts.*3 bad checksums'):
        bus.transact(1, protocol.Command.PING)


def test_silent_module_times_out_within_the_retry_budget(emu, bus):
    emu.silent_ids.add(3)
    start = time.monotonic()
    with pytest.raises(DeviceError, match=f'{emu.port}: module 3 did not answer GET_MEASUREMENTS'):
        bus.get_measurements(3)
    assert time.monotonic() - start < 3 * 0.05 + 1.0  # bounded: 3 attempts of 50 ms, slack for a loaded CI
    assert bus.ping(3) is False and bus.ping(4) is True


def test_unknown_command_gets_no_answer_and_the_bus_keeps_working(emu, bus):
    with pytest.raises(InputError, match='command'):
        bus.transact(1, 99)  # refused locally
    with pytest.raises(DeviceError, match='did not answer 99'):
        bus.transact(1, 99, allow_unknown=True, retries=0)
    assert emu.unknown_commands == 1
    assert bus.ping(1)


@pytest.mark.parametrize('call', [
    lambda b: b.set_inputs(1, 15001 * TICK, 0.0),
    lambda b: b.set_pos_stiff(1, 0.0, 0.8),             # preset limit 4000 ticks = 0.767 rad
    lambda b: b.set_pos_stiff(1, 2.6, 0.5),             # equilibrium beyond 15000 - 2608 ticks
    lambda b: b.set_pos_stiff(1, float('nan'), 0.5),
])
def test_out_of_range_references_are_rejected_before_sending(emu, bus, call):
    assert bus.ping(1)
    time.sleep(0.02)
    before = emu.request_count
    with pytest.raises(InputError):
        call(bus)
    time.sleep(0.05)
    assert emu.request_count == before


def test_per_module_limits(emu):
    limits = {1: protocol.ModuleLimits(preset_limit=3000)}
    with ModuleBus(emu.port, limits=limits) as bus:
        with pytest.raises(InputError, match='preset limit 3000 ticks'):
            bus.set_pos_stiff(1, 0.0, 0.6)
        bus.set_pos_stiff(2, 0.0, 0.6)  # module 2: default 4000 ticks


def test_closed_port_then_reconnect_when_it_comes_back(tmp_path):
    link = tmp_path / 'ttyVSA'
    first = ModuleEmulator([1], link=link).start()
    bus = ModuleBus(str(link), timeout=0.05, retries=1)
    try:
        assert bus.ping(1)
        first.close()
        with pytest.raises(DeviceError, match='disappeared|cannot open'):
            bus.get_measurements(1)
        assert not bus.is_open
        with pytest.raises(DeviceError, match='cannot open'):
            bus.ping(1)
        with ModuleEmulator([1], link=link) as second:
            assert bus.ping(1)
            assert bus.reconnects == 1
    finally:
        bus.close()


def test_missing_port_and_other_baud(emu):
    with pytest.raises(DeviceError, match='/dev/does-not-exist: cannot open'):
        ModuleBus('/dev/does-not-exist').ping(1)
    with ModuleBus(emu.port, baudrate=460_800) as bus:
        assert bus.ping(1) and bus._serial.baudrate == 460_800
    with pytest.raises(InputError, match='baudrate'):
        ModuleBus(emu.port, baudrate=0)


@pytest.mark.parametrize('kwargs, field', [
    (dict(timeout=float('inf')), r'timeout: got inf, expected a reply timeout in \(0, 10\] s'),
    (dict(timeout=float('nan')), 'timeout'), (dict(timeout=0), 'timeout'), (dict(timeout=-1.0), 'timeout'),
    (dict(retries=-1), r'retries: got -1, expected an integer 0\.\.10'), (dict(retries=11), 'retries'),
])
def test_timing_is_validated_in_the_constructor_and_per_call(emu, kwargs, field):
    with pytest.raises(InputError, match=field):
        ModuleBus(emu.port, **kwargs)
    with ModuleBus(emu.port) as bus:
        before = emu.request_count
        with pytest.raises(InputError, match=field):
            bus.transact(1, protocol.Command.PING, **kwargs)   # refused before anything is sent
        time.sleep(0.02)
        assert emu.request_count == before and bus.ping(1)


def test_standalone_emulator_prints_its_port():
    proc = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.vsa.emulator', '--ids', '1', '2',
                             '--time-constant', '0'], stdout=subprocess.PIPE, text=True)
    try:
        port = proc.stdout.readline().strip()
        assert port.startswith('/dev/')
        with ModuleBus(port) as bus:
            assert bus.scan(range(1, 4)) == [1, 2]
    finally:
        proc.terminate()
        assert proc.wait(timeout=10) == 0
