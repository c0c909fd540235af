"""Transports: USB through pyusb with a fake backend, serial through pyserial URLs, file, sim.

The USB tests drive the real ``usb.core`` code (find, descriptors, claim, endpoints, control
requests) over :class:`FakeBackend`, a pyusb ``IBackend`` whose devices script their IN replies
and record OUT writes, with faults injected per call. Every error test checks the class, the
advice and that it came within its deadline.
"""

from __future__ import annotations

import os
import sys
import time
from collections import deque
from types import SimpleNamespace

import pytest

pytest.importorskip("usb.core")
pytest.importorskip("serial")

import usb.backend  # noqa: E402
import usb.core  # noqa: E402

from drivers.alps.link import AlpsLink, RawLink  # noqa: E402
from drivers.alps.opcodes import LINK, STATUS_LENGTH  # noqa: E402
from drivers.alps.simulator import TRAILER, SimulatedAlps  # noqa: E402
from drivers.transports import open_transport, parse_usb_uri  # noqa: E402
from drivers.transports.errors import (DeviceBusy, DeviceNotFound, Disconnected,  # noqa: E402
                                       MissingDependency, PermissionDenied, ProtocolError,
                                       ShortWrite, TransportTimeout, UDEV_RULES_FILE)
from drivers.transports.usb import parse_device_id  # noqa: E402

MARGIN_S = 0.5          # scheduling slack on a loaded 2-core machine
ALPS_VID, ALPS_PID = 0x044E, 0x2002
DEVICE_ID = b"MFG:ALPS;MDL:MD-5500_T-03;CMD:RGL;CLS:PRINTER;"


# ============================================================================ fake pyusb backend
def _usb_error(errno, text):
    code = {13: -3, 16: -6, 19: -4, 110: -7, 32: -9}.get(errno, -99)
    cls = usb.core.USBTimeoutError if errno == 110 else usb.core.USBError
    return cls(text, code, errno)


class FakeDevice:
    """One fake USB device.

    ``replies``: queue of byte strings, one per IN transfer. ``writes``: OUT transfers.
    ``faults``: {"set_configuration" | "claim" | "detach" | "write" | "read": errno,
    "short_write": count}. ``sim``: a SimulatedAlps answering instead of ``replies`` (an IN
    transfer with a timeout of 1 ms is the open-time drain, which the spec prescribes).
    """

    def __init__(self, vid=ALPS_VID, pid=ALPS_PID, product="MD-5500_T-03", serial="S1",
                 configured=True, kernel_driver=True, interface_class=7, packet=64, sim=None,
                 device_id=DEVICE_ID):
        self.vid, self.pid, self.product, self.serial = vid, pid, product, serial
        self.config_value = 1 if configured else 0
        self.kernel_driver, self.interface_class = kernel_driver, interface_class
        self.packet = packet
        self.detached = self.reattached = False
        self.claimed: set[int] = set()
        self.replies: deque[bytes] = deque()
        self.writes: list[bytes] = []
        self.read_sizes: list[int] = []
        self.timeouts_ms: list[int] = []
        self.ctrl: list[tuple] = []
        self.faults: dict[str, int] = {}
        self.sim = sim
        self.device_id = len(device_id + b"xx").to_bytes(2, "big") + device_id
        self.closed = 0


class FakeBackend(usb.backend.IBackend):
    def __init__(self, *devices):
        self.devices = list(devices)

    def enumerate_devices(self):
        return iter(self.devices)

    def get_device_descriptor(self, d):
        return SimpleNamespace(bLength=18, bDescriptorType=1, bcdUSB=0x0110, bDeviceClass=0,
                               bDeviceSubClass=0, bDeviceProtocol=0, bMaxPacketSize0=8,
                               idVendor=d.vid, idProduct=d.pid, bcdDevice=0x0100,
                               iManufacturer=1, iProduct=2, iSerialNumber=3,
                               bNumConfigurations=1, address=5, bus=1, port_number=2,
                               port_numbers=(2,), speed=2)

    def get_configuration_descriptor(self, d, config):
        return SimpleNamespace(bLength=9, bDescriptorType=2, wTotalLength=32, bNumInterfaces=1,
                               bConfigurationValue=1, iConfiguration=0, bmAttributes=0xC0,
                               bMaxPower=1, extra_descriptors=[])

    def get_interface_descriptor(self, d, intf, alt, config):
        if intf > 0 or alt > 0:
            raise IndexError
        return SimpleNamespace(bLength=9, bDescriptorType=4, bInterfaceNumber=0,
                               bAlternateSetting=0, bNumEndpoints=2,
                               bInterfaceClass=d.interface_class, bInterfaceSubClass=1,
                               bInterfaceProtocol=2, iInterface=0, extra_descriptors=[])

    def get_endpoint_descriptor(self, d, ep, intf, alt, config):
        address = (0x01, 0x82)[ep]
        return SimpleNamespace(bLength=7, bDescriptorType=5, bEndpointAddress=address,
                               bmAttributes=0x02, wMaxPacketSize=d.packet, bInterval=0,
                               bRefresh=0, bSynchAddress=0, extra_descriptors=[])

    def open_device(self, d):
        if "open" in d.faults:
            raise _usb_error(d.faults["open"], "open failed")
        return d

    def close_device(self, d):
        d.closed += 1

    def set_configuration(self, d, value):
        if "set_configuration" in d.faults:
            raise _usb_error(d.faults["set_configuration"], "set_configuration failed")
        d.config_value = value

    def get_configuration(self, d):
        return d.config_value

    def claim_interface(self, d, intf):
        if "claim" in d.faults:
            raise _usb_error(d.faults["claim"], "claim failed")
        d.claimed.add(intf)

    def release_interface(self, d, intf):
        d.claimed.discard(intf)

    def is_kernel_driver_active(self, d, intf):
        return d.kernel_driver and not d.detached

    def detach_kernel_driver(self, d, intf):
        if "detach" in d.faults:
            raise _usb_error(d.faults["detach"], "detach failed")
        d.detached = True

    def attach_kernel_driver(self, d, intf):
        d.detached, d.reattached = False, True

    def bulk_write(self, d, ep, intf, data, timeout):
        d.timeouts_ms.append(timeout)
        data = bytes(data)
        if "write" in d.faults:
            err = d.faults["write"]
            if err == 110:
                time.sleep(timeout / 1000)
            raise _usb_error(err, "write failed")
        if "short_write" in d.faults:
            d.writes.append(data[:d.faults["short_write"]])
            return d.faults["short_write"]
        d.writes.append(data)
        if d.sim is not None:          # libusb reports a device lost mid-transfer as errno 19
            try:
                n = d.sim.host_write(data)
            except ConnectionError:
                n = None
            if n is None or not d.sim.connected:
                raise _usb_error(19, "No such device (it may have been disconnected)")
            return n
        return len(data)

    def bulk_read(self, d, ep, intf, buff, timeout):
        d.timeouts_ms.append(timeout)
        d.read_sizes.append(len(buff))
        if "read" in d.faults:
            if d.faults["read"] == 110:
                time.sleep(timeout / 1000)
            raise _usb_error(d.faults["read"], "read failed")
        if d.sim is not None:
            try:
                got = (d.sim.host_drain()[:len(buff)] if timeout <= 1
                       else d.sim.host_read(len(buff), timeout / 1000))
            except ConnectionError:
                raise _usb_error(19, "No such device") from None
        elif d.replies:
            got = d.replies.popleft()
            if len(got) > len(buff):
                raise usb.core.USBError("Overflow", -8, 75)
        else:
            got = b""
        if not got:
            time.sleep(timeout / 1000)
            raise _usb_error(110, "Operation timed out")
        buff[:len(got)] = type(buff)("B", got)
        return len(got)

    def ctrl_transfer(self, d, bmRequestType, bRequest, wValue, wIndex, data, timeout):
        d.ctrl.append((bmRequestType, bRequest, wValue, wIndex, len(data), timeout))
        if bmRequestType == 0x80 and bRequest == 6 and wValue >> 8 == 3:   # string descriptor
            index = wValue & 0xFF
            text = {1: "ALPS", 2: d.product, 3: d.serial}.get(index)
            raw = b"\x04\x03\x09\x04" if index == 0 else (
                bytes((2 + 2 * len(text), 3)) + text.encode("utf-16-le"))
        elif (bmRequestType, bRequest) == (0xA1, 0):                        # 1284 device id
            raw = d.device_id
        else:
            raise _usb_error(32, "Pipe error")
        raw = raw[:len(data)]
        data[:len(raw)] = type(data)("B", raw)
        return len(raw)


def open_usb(*devices, uri="usb://044e:2002", **kw):
    return open_transport(uri, backend=FakeBackend(*devices), **kw)


# ============================================================================ URIs
def test_unknown_scheme_lists_the_schemes():
    with pytest.raises(ValueError) as info:
        open_transport("tcp://10.0.0.1:9100")
    for scheme in ("usb://", "serial:", "file://", "sim://"):
        assert scheme in str(info.value)


def test_usb_uri_parsing():
    assert parse_usb_uri("usb://044e:2002") == (0x044E, 0x2002, None)
    assert parse_usb_uri("usb://056E:5002/ABC123") == (0x056E, 0x5002, "ABC123")
    for bad in ("usb://044e", "usb://zz:2002", "usb://12345:1"):
        with pytest.raises(ValueError, match="VID:PID"):
            parse_usb_uri(bad)


# ============================================================================ USB
def test_usb_open_detaches_claims_reads_device_id_and_reattaches_on_close():
    dev = FakeDevice()
    t = open_usb(dev, timeout_s=2.0)
    assert dev.detached and dev.claimed == {0}
    assert t.device_id["MFG"] == "ALPS" and t.device_id["MDL"] == "MD-5500_T-03"
    req = [c for c in dev.ctrl if c[:2] == (0xA1, 0)]
    assert req == [(0xA1, 0, 0, 0 << 8, 1023, 2000)]
    assert t.ep_out.bEndpointAddress == 0x01 and t.ep_in.bEndpointAddress == 0x82
    t.close()
    assert dev.reattached and not dev.claimed
    t.close()                                              # idempotent


def test_usb_unconfigured_device_gets_configured():
    dev = FakeDevice(configured=False, kernel_driver=False)
    with open_usb(dev):
        assert dev.config_value == 1 and not dev.detached
    assert not dev.reattached                              # nothing was detached


def test_usb_scripted_replies_and_recorded_writes():
    dev = FakeDevice()
    dev.replies.extend([b"\x06", b"\x02\x80\x21\x00\x00" + bytes(20), bytes(13)])
    with open_usb(dev) as t:
        t.write(b"\x05\xff", 1.0)
        assert t.read(1, 1.0) == b"\x06"
        t.write(b"\x05\x01", 1.0)
        status = t.read(STATUS_LENGTH, 1.0)                # arrives in two IN transfers
        assert len(status) == STATUS_LENGTH and status.startswith(b"\x02\x80\x21")
    assert dev.writes == [b"\x05\xff", b"\x05\x01"]
    assert all(size % dev.packet == 0 for size in dev.read_sizes)   # whole packets: no overflow


def test_usb_timeouts_are_milliseconds_never_zero():
    dev = FakeDevice()
    with open_usb(dev) as t:
        t.write(b"x", 0.25)
        t.write(b"x", 0.0001)
    assert dev.timeouts_ms[-2:] == [250, 1]


def test_usb_device_not_found_lists_connected_devices():
    other = FakeDevice(vid=0x046D, pid=0xC52B, product="USB Receiver")
    with pytest.raises(DeviceNotFound) as info:
        open_usb(other)
    assert "046d:c52b USB Receiver" in str(info.value)
    assert info.value.connected == ["046d:c52b USB Receiver"]


def test_usb_serial_number_selects_the_device():
    a, b = FakeDevice(serial="AAA"), FakeDevice(serial="BBB")
    with open_usb(a, b, uri="usb://044e:2002/BBB"):
        assert b.claimed and not a.claimed
    with pytest.raises(DeviceNotFound):
        open_usb(a, uri="usb://044e:2002/ZZZ")


@pytest.mark.parametrize("where", ["open", "claim", "set_configuration"])
def test_usb_permission_denied_gives_the_udev_rule(where):
    dev = FakeDevice(configured=where != "set_configuration")
    dev.faults[where] = 13
    with pytest.raises(PermissionDenied) as info:
        open_usb(dev)
    advice = info.value.advice
    assert ('SUBSYSTEM=="usb", ATTR{idVendor}=="044e", ATTR{idProduct}=="2002", '
            'MODE="0660", TAG+="uaccess"') in advice
    assert UDEV_RULES_FILE in advice and "udevadm control --reload-rules" in advice
    assert info.value.errno == 13 and isinstance(info.value, PermissionError)


def test_usb_busy_says_how_to_release_it():
    dev = FakeDevice()
    dev.faults["claim"] = 16
    with pytest.raises(DeviceBusy) as info:
        open_usb(dev)
    assert "rmmod usblp" in info.value.advice and "cups" in info.value.advice.lower()
    assert dev.reattached                                   # driver given back after failure


def test_usb_read_timeout_within_deadline():
    dev = FakeDevice()
    dev.faults["read"] = 110
    with open_usb(dev) as t:
        start = time.monotonic()
        with pytest.raises(TransportTimeout) as info:
            t.read(1, 0.2)
        assert time.monotonic() - start < 0.2 + MARGIN_S
    assert "usb://044e:2002" in str(info.value) and "1 byte" in str(info.value)
    assert isinstance(info.value, TimeoutError)


def test_usb_silent_device_times_out_within_deadline():
    dev = FakeDevice()                                      # no replies scripted
    with open_usb(dev) as t:
        start = time.monotonic()
        with pytest.raises(TransportTimeout, match="awaiting 38 byte"):
            t.read(38, 0.15)
        assert time.monotonic() - start < 0.15 + MARGIN_S


def test_usb_write_timeout():
    dev = FakeDevice()
    dev.faults["write"] = 110
    with open_usb(dev) as t:
        start = time.monotonic()
        with pytest.raises(TransportTimeout):
            t.write(b"\x05\xff", 0.1)
        assert time.monotonic() - start < 0.1 + MARGIN_S


def test_usb_cable_pulled_on_write():
    dev = FakeDevice()
    dev.faults["write"] = 19
    with open_usb(dev) as t:
        with pytest.raises(Disconnected) as info:
            t.write(b"\x02\x01\x00\x00\x00", 1.0)
    assert info.value.errno == 19 and "reconnect" in info.value.advice


def test_usb_short_write_detected():
    dev = FakeDevice()
    dev.faults["short_write"] = 3
    with open_usb(dev) as t:
        with pytest.raises(ShortWrite) as info:
            t.write(b"0123456789", 1.0)
    assert (info.value.sent, info.value.expected) == (3, 10)


def test_usb_stall_is_a_protocol_error():
    dev = FakeDevice()
    dev.faults["read"] = 32
    with open_usb(dev) as t:
        with pytest.raises(ProtocolError, match="stalled"):
            t.read(1, 0.5)


def test_usb_drain_discards_pending_replies():
    dev = FakeDevice()
    dev.replies.extend([b"\x06", b"\x06\x06"])
    with open_usb(dev) as t:
        assert t.drain() == b"\x06\x06\x06"
        assert t.drain() == b""


def test_usb_no_libusb_backend(monkeypatch):
    def no_backend(*a, **k):
        raise usb.core.NoBackendError("No backend available")
    monkeypatch.setattr(usb.core, "find", no_backend)
    with pytest.raises(MissingDependency) as info:
        open_transport("usb://044e:2002")
    assert "libusb" in info.value.advice and "apt install libusb-1.0-0" in info.value.advice


def test_missing_pyusb_and_pyserial(monkeypatch):
    for mod in ("usb", "usb.core", "usb.util", "serial"):
        monkeypatch.setitem(sys.modules, mod, None)
    with pytest.raises(MissingDependency, match="pyusb") as info:
        open_transport("usb://044e:2002")
    assert "pip install pyusb" in info.value.advice
    with pytest.raises(MissingDependency, match="pyserial"):
        open_transport("serial:loop://")


def test_device_id_parsing():
    raw = len(DEVICE_ID + b"xx").to_bytes(2, "big") + DEVICE_ID
    assert parse_device_id(raw)["CMD"] == "RGL"
    assert parse_device_id(b"\x00\x22MANUFACTURER:ALPS;MODEL:MD-5000;")["MDL"] == "MD-5000"
    assert parse_device_id(b"\x7f\xffMDL:MD-5000;")["MDL"] == "MD-5000"      # bad length: all
    assert parse_device_id(b"") == {}


def test_whole_job_over_pyusb_to_the_simulator():
    sim = SimulatedAlps(decode=False)
    dev = FakeDevice(sim=sim)
    job = bytes(range(256)) * 300 + TRAILER                 # 76806 bytes: three chunks
    with open_usb(dev) as t:
        link = AlpsLink(t, timeout_s=2.0).open()
        assert link.send_job(job) == 3
        assert link.wait_until_done(timeout_s=5.0, poll_s=0.0).state.name == "DONE"
    assert sim.received == [job] and not sim.wedged
    assert all(len(w) <= 4 + 32764 for w in dev.writes)


def test_link_over_pyusb_reports_a_pulled_cable():
    sim = SimulatedAlps(decode=False, fault="cable_pulled", after=1)
    dev = FakeDevice(sim=sim)
    with open_usb(dev) as t:
        link = AlpsLink(t, timeout_s=1.0).open()
        with pytest.raises(Disconnected):
            link.send_job(b"\x00" * 70000 + TRAILER)


# ============================================================================ serial
def test_serial_loop_roundtrip_and_read_timeout():
    with open_transport("serial:loop://", timeout_s=1.0) as t:
        t.write(b"hello", 1.0)
        assert t.read(5, 1.0) == b"hello"
        start = time.monotonic()
        with pytest.raises(TransportTimeout, match="serial:loop://"):
            t.read(1, 0.1)
        assert time.monotonic() - start < 0.1 + MARGIN_S


def test_serial_loop_full_buffer_times_out_instead_of_blocking():
    # loop:// holds 4096 bytes; nobody reads, so the write must fail by its deadline.
    with open_transport("serial:loop://", baudrate=10_000_000) as t:
        start = time.monotonic()
        with pytest.raises(TransportTimeout):
            t.write(b"\xAA" * 5000, 0.2)
        assert time.monotonic() - start < 0.2 + MARGIN_S
        assert len(t.drain()) == 4096


def test_serial_alpssim_handler_with_pyserial():
    import serial

    from drivers.transports.serial import register_url_handlers

    register_url_handlers()
    port = serial.serial_for_url("alpssim://?decode=0", timeout=1.0)
    port.write(LINK["hello"])
    assert port.read(1) == bytes((LINK["ack"],))
    port.write(LINK["status"])
    assert len(port.read(STATUS_LENGTH)) == STATUS_LENGTH
    assert not port.simulator.wedged
    port.close()


def test_whole_job_over_pyserial_alpssim():
    t = open_transport("serial:alpssim://alps-md5500?decode=0")
    sim = t.port.simulator
    job = os.urandom(80000).replace(TRAILER, b"") + TRAILER
    with AlpsLink(t, timeout_s=2.0) as link:
        link.send_job(job)
        link.wait_until_done(timeout_s=5.0, poll_s=0.0)
    assert sim.received == [job] and max(sim.chunk_sizes) <= 32764 and not sim.wedged


def test_serial_alpssim_cable_pulled_is_disconnected():
    t = open_transport("serial:alpssim://?decode=0&fault=cable_pulled&after=0")
    link = AlpsLink(t, timeout_s=1.0).open()
    with pytest.raises(Disconnected):
        link.send_job(b"\x01" * 100 + TRAILER)


def test_serial_missing_device_path():
    with pytest.raises(DeviceNotFound):
        open_transport("serial:/dev/does-not-exist-ttyX")


# ============================================================================ file
def test_file_transport_writes_exact_bytes_atomically(tmp_path):
    final = tmp_path / "jobs" / "sheet.rgl"
    final.parent.mkdir()
    payload = [os.urandom(1000), os.urandom(70000), b"\x1b\x65"]
    t = open_transport(f"file://{final}")
    for part in payload:
        t.write(part, 1.0)
        assert not final.exists()                           # nothing under the final name yet
    assert t.temp_path.exists() and t.temp_path.parent == final.parent
    assert t.drain() == b"" and not t.readable
    with pytest.raises(TransportTimeout):
        t.read(1, 1.0)
    t.close()
    assert final.read_bytes() == b"".join(payload)
    assert not t.temp_path.exists()
    assert [p.name for p in final.parent.iterdir()] == ["sheet.rgl"]


def test_file_transport_interrupted_leaves_old_file_untouched(tmp_path):
    final = tmp_path / "sheet.rgl"
    final.write_bytes(b"previous job")
    with pytest.raises(KeyboardInterrupt):
        with open_transport(f"file://{final}") as t:
            t.write(b"partial", 1.0)
            raise KeyboardInterrupt
    assert final.read_bytes() == b"previous job"
    assert [p.name for p in tmp_path.iterdir()] == ["sheet.rgl"]


def test_file_transport_takes_raw_jobs_but_not_the_packet_link(tmp_path):
    final = tmp_path / "raw.rgl"
    job = b"\x1b\x25\x80\x41" + bytes(40000) + TRAILER
    with open_transport(f"file://{final}") as t:
        RawLink(t).open().send_job(job)
        with pytest.raises(ValueError, match="replies"):
            AlpsLink(t)
    assert final.read_bytes() == job


# ============================================================================ sim
def test_sim_uri_options_and_stray_read_wedges():
    t = open_transport("sim://alps-md5500?fault=slow_ack&delay_s=0.01&cassettes=white,black")
    sim = t.simulator
    assert sim.faults == {"slow_ack"} and sim.delay_s == 0.01
    assert sim.cassettes == ["white", "black"]
    start = time.monotonic()
    with pytest.raises(TransportTimeout):
        t.read(1, 0.1)                                      # nothing is due: the printer wedges
    assert time.monotonic() - start < 0.1 + MARGIN_S
    assert sim.wedged
    t.write(LINK["hello"], 1.0)
    with pytest.raises(TransportTimeout):
        t.read(1, 0.1)                                      # wedged: silent until power cycle
    sim.power_cycle()
    t.write(LINK["hello"], 1.0)
    assert t.read(1, 1.0) == bytes((LINK["ack"],))


def test_sim_uri_rejects_unknown_options():
    with pytest.raises(ValueError, match="unknown simulator option"):
        open_transport("sim://alps-md5500?colour=red")
    with pytest.raises(ValueError, match="unknown fault"):
        open_transport("sim://alps-md5500?fault=explode")
    with pytest.raises(ValueError, match="unknown simulated model"):
        open_transport("sim://hp-laserjet")


@pytest.mark.parametrize("query, named", [
    ("after=x", "after='x': a whole number >= 0"),
    ("after=-1", "after='-1'"),
    ("delay_s=abc", "delay_s='abc': a number of seconds >= 0"),
    ("delay_s=inf", "delay_s='inf'"),
    ("ink=purple", "ink='purple': unknown ink"),
    ("polls_per_pass=0", "polls_per_pass='0'"),
    ("render=maybe", "render='maybe': 1 or 0"),
    ("decode=2", "decode='2'"),
    ("render_dpi=7", "render_dpi='7': a resolution dividing 600"),
    ("render_dpi=abc", "render_dpi='abc'"),
    ("cassettes=white,gold", "cassettes='white,gold': unknown cassette"),
    ("fault=explode", "fault='explode': unknown fault"),
    ("out=", "out=''"),
])
def test_sim_uri_values_are_checked_and_the_parameter_named(query, named):
    uri = f"sim://alps-md5500?{query}"
    with pytest.raises(ValueError) as err:
        open_transport(uri)
    assert str(err.value).startswith(f"{uri}: ") and named in str(err.value)
    assert "invalid literal" not in str(err.value) and "\n" not in str(err.value)


def test_sim_uri_good_values():
    sim = open_transport("sim://alps-md5500?after=2&delay_s=0.5&ink=magenta&polls_per_pass=3"
                         "&render=yes&decode=1&render_dpi=full&cassettes=white,-,black").simulator
    assert (sim.after, sim.delay_s, sim.ribbon_out_ink, sim.polls_per_pass) == (2, 0.5, "magenta", 3)
    assert sim.render is True and sim.render_dpi is None
    assert sim.cassettes == ["white", None, "black"]


# ============================================================================ bad file:// addresses
def test_file_into_a_missing_folder_is_bad_input_and_creates_nothing(tmp_path):
    from drivers.transports import InvalidDevice, check_device

    uri = f"file://{tmp_path}/no/such/folder/sheet.rgl"
    for attempt in (lambda: open_transport(uri), lambda: check_device(uri)):
        with pytest.raises(InvalidDevice) as err:
            attempt()
        assert isinstance(err.value, ValueError)                 # bad input, not a printer fault
        assert f"{tmp_path}/no/such/folder does not exist" in str(err.value)
    assert list(tmp_path.iterdir()) == []                         # no tree made


def test_file_naming_a_folder_is_bad_input(tmp_path):
    from drivers.transports import InvalidDevice, check_device

    for attempt in (lambda: open_transport(f"file://{tmp_path}"),
                    lambda: check_device(f"file://{tmp_path}")):
        with pytest.raises(InvalidDevice, match="is a folder"):
            attempt()
    (tmp_path / "plain").write_text("x")
    with pytest.raises(InvalidDevice, match="is not a folder"):
        check_device(f"file://{tmp_path}/plain/sheet.rgl")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain"]


@pytest.mark.parametrize("uri, match", [
    ("carrier-pigeon://x", "unknown transport"),
    ("usb://zz:1", "bad USB address"),
    ("serial:", "bad serial address"),
    ("file://", "bad file address"),
    ("sim://alps-md5500?after=x", "after='x'"),
    ("sim://hp-laserjet", "unknown simulated model"),
])
def test_check_device_refuses_bad_addresses_without_opening_anything(uri, match):
    from drivers.transports import check_device

    with pytest.raises(ValueError, match=match):
        check_device(uri)


def test_check_device_accepts_good_addresses(tmp_path):
    from drivers.transports import check_device

    for uri in ("usb://044e:2002", "serial:/dev/ttyUSB9", f"file://{tmp_path}/a.rgl",
                "sim://alps-md5500?out=/nonexistent/later&render_dpi=75"):
        check_device(uri)                                          # nothing opened or written
    assert list(tmp_path.iterdir()) == []
