"""/dev/port access: byte I/O at file offsets and an operator's error for each refusal.

The refusals are the kernel's own: a missing path (ENOENT), a file this process may not
open (EACCES, with privileges dropped in a child when running as root), an immutable file
(EPERM, as /dev/port gives without CAP_SYS_RAWIO or under lockdown). The port "device" is
a real file in a tmp dir: /dev/port is a file whose offset is the port number.
"""

import errno
import os
import pickle

import pytest

from hardware.daq import (
    BoardNotFoundError,
    DaqConfig,
    Das1600Config,
    Das1600Daq,
    DevPort,
    KernelLockdownError,
    PortAccessError,
    PortDeviceMissingError,
    PortPermissionError,
    SelfCheckError,
)
from hardware.daq.portio import kernel_lockdown, port_open_error

PORT_SPACE = 0x800
BASE = 0x300


@pytest.fixture
def port_file(tmp_path):
    path = tmp_path / "port"
    path.write_bytes(bytes(PORT_SPACE))
    return path


@pytest.fixture
def lockdown_file(tmp_path):
    def write(text: str) -> str:
        path = tmp_path / "lockdown"
        path.write_text(text)
        return str(path)

    return write


def test_inb_and_outb_are_bytes_at_file_offset_equal_to_the_port(port_file):
    port = DevPort.open(str(port_file))
    port.outb(0x303, 0xC5)
    port.outb(0x7FF, 0x01)
    assert port.inb(0x303) == 0xC5
    assert port.inb(0x302) == 0x00
    port.close()
    data = port_file.read_bytes()
    assert data[0x303] == 0xC5 and data[0x7FF] == 0x01


def test_reading_past_the_port_space_is_an_oserror(port_file):
    port = DevPort.open(str(port_file))
    with pytest.raises(OSError, match="short read"):
        port.inb(PORT_SPACE + 1)
    port.close()


def test_missing_port_device(tmp_path):
    with pytest.raises(PortDeviceMissingError, match=r"port does not exist.*CONFIG_DEVPORT"):
        DevPort.open(str(tmp_path / "port"))


def _open_unprivileged(path: str) -> PortAccessError:
    """DevPort.open as an unprivileged user; the exception it raised."""
    if os.geteuid() != 0:
        os.chmod(path, 0)
        with pytest.raises(PortAccessError) as caught:
            DevPort.open(path)
        return caught.value
    read_end, write_end = os.pipe()
    child = os.fork()
    if child == 0:
        try:
            os.close(read_end)
            os.setgroups([])
            os.setresgid(65534, 65534, 65534)
            os.setresuid(65534, 65534, 65534)
            try:
                DevPort.open(path)
                result = None
            except PortAccessError as exc:
                result = exc
            os.write(write_end, pickle.dumps(result))
        finally:
            os._exit(0)
    os.close(write_end)
    with os.fdopen(read_end, "rb") as f:
        data = f.read()
    os.waitpid(child, 0)
    return pickle.loads(data)


def test_permission_denied_names_root_and_cap_sys_rawio(port_file):
    os.chmod(port_file, 0o600)
    error = _open_unprivileged(str(port_file))
    assert isinstance(error, PortPermissionError)
    assert "permission denied" in str(error) and "CAP_SYS_RAWIO" in str(error)


def _eperm() -> OSError:
    """The refusal open(2) gives root without CAP_SYS_RAWIO, or anyone under lockdown."""
    return OSError(errno.EPERM, os.strerror(errno.EPERM))


def test_eperm_without_lockdown_means_no_cap_sys_rawio(lockdown_file):
    lockdown = lockdown_file("[none] integrity confidentiality\n")
    error = port_open_error(_eperm(), "/dev/port", lockdown)
    assert type(error) is PortPermissionError and "lacks CAP_SYS_RAWIO" in str(error)


def test_eperm_under_lockdown_names_the_lockdown(lockdown_file):
    lockdown = lockdown_file("none [integrity] confidentiality\n")
    error = port_open_error(_eperm(), "/dev/port", lockdown)
    assert isinstance(error, KernelLockdownError)
    assert "lockdown is active ('integrity'" in str(error) and "Secure Boot" in str(error)


@pytest.mark.parametrize(
    ("text", "mode"),
    [
        ("[none] integrity confidentiality\n", None),
        ("none integrity [confidentiality]\n", "confidentiality"),
        ("garbage", None),
    ],
)
def test_kernel_lockdown_reads_the_bracketed_mode(lockdown_file, text, mode):
    assert kernel_lockdown(lockdown_file(text)) == mode


def test_no_lockdown_file_means_no_lockdown(tmp_path):
    assert kernel_lockdown(str(tmp_path / "absent")) is None


def test_other_open_errors_keep_the_kernels_words(tmp_path):
    error = port_open_error(
        OSError(errno.EBUSY, os.strerror(errno.EBUSY)), "/dev/port", str(tmp_path / "x")
    )
    assert type(error) is PortAccessError and "busy" in str(error)


def test_driver_on_an_empty_port_space_finds_no_board_and_writes_nothing(port_file):
    config = DaqConfig(das1600=Das1600Config(port_path=str(port_file)))
    with pytest.raises(BoardNotFoundError, match="ID bits read 0x00"):
        Das1600Daq(config).open()
    assert port_file.read_bytes() == bytes(PORT_SPACE)


def test_driver_through_dev_port_attaches_then_fails_its_self_check_with_outputs_zero(port_file):
    """A file answers the ID but is no A/D: the mux check catches it, the DACs end at 0."""
    image = bytearray(PORT_SPACE)
    image[BASE + 3] = 0xC0
    image[BASE + 4 : BASE + 8] = b"\xf0\xff\xf0\xff"
    port_file.write_bytes(bytes(image))
    config = DaqConfig(das1600=Das1600Config(port_path=str(port_file)))
    with pytest.raises(SelfCheckError, match="converted channel 0 when channel 1 was selected"):
        Das1600Daq(config).open()
    data = port_file.read_bytes()
    assert data[BASE + 0x406] == 0x40
    assert data[BASE + 4 : BASE + 8] == bytes(4)
