"""Helpers for the Python interoperability checks in tests/python/: find the urcan binary and run
`urcan emulate` for the length of a `with` block (killed and reaped on exit, whatever happens).

Not a check itself (it lives in a subdirectory, so scripts/vcan-run.sh does not run it)."""
import os
import pathlib
import subprocess
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[3]
IFACE = os.environ.get("URCAN_VCAN", "vcan0")
EDS = str(ROOT / "config" / "drive.eds")


def urcan_bin() -> str:
    """$URCAN_BIN (scripts/vcan-tests.sh sets it to the binary it built), else the release
    binary under $CARGO_TARGET_DIR or target/."""
    cands = []
    if os.environ.get("URCAN_BIN"):
        cands.append(pathlib.Path(os.environ["URCAN_BIN"]))
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    cands += [target / "release" / "urcan", target / "debug" / "urcan"]
    for c in cands:
        if c.is_file() and os.access(c, os.X_OK):
            return str(c)
    raise SystemExit(f"no urcan binary (tried {', '.join(map(str, cands))}): "
                     "run `cargo build --release --bin urcan` or set URCAN_BIN")


def plant_args(args=()):
    """`--plant fast` in the TCG guest (where the reference plant cannot keep real time: floating
    point is emulated in software), nothing elsewhere or when the caller chose a plant."""
    if "--plant" in args or os.environ.get("URCAN_IN_GUEST") != "1":
        return []
    return ["--plant", "fast"]


class Emulator:
    """`urcan emulate --iface IFACE ARGS...` until the end of the with-block. Waits until the
    six drives report their boot (the emulator prints "node   6: NMT BootUp -> ...")."""

    def __init__(self, *args: str, timeout: float = 30.0):
        self.args = [urcan_bin(), "emulate", "--iface", IFACE, *plant_args(args), *args]
        self.timeout = timeout
        self.proc = None
        self.log = tempfile.NamedTemporaryFile(prefix="urcan-emulate-", suffix=".log",
                                               delete=False)

    def __enter__(self):
        self.proc = subprocess.Popen(self.args, stdin=subprocess.DEVNULL, stdout=self.log,
                                     stderr=subprocess.STDOUT)
        deadline = time.monotonic() + self.timeout
        while "node   6: NMT BootUp" not in self.output():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.__exit__(None, None, None)
                raise RuntimeError(f"{' '.join(self.args)} did not boot:\n{self.output()}")
            time.sleep(0.05)
        return self

    def output(self) -> str:
        return pathlib.Path(self.log.name).read_text(errors="replace")

    def __exit__(self, *exc):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
        if self.proc is not None:
            self.proc.wait(timeout=10)
        self.log.close()
        return False

    def remove_log(self):
        try:
            os.unlink(self.log.name)
        except OSError:
            pass
