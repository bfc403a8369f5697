"""``csa device``: check an input device live, stream one over UDP, list devices.

Only click is imported at module level; the devices load inside the commands.
"""

from __future__ import annotations

import json
import math
import sys
import time

import click

from ..errors import CsaError, one_line

#: Refresh rate of the live bars, Hz (terminal); without a terminal one block per second.
REFRESH_HZ = 20.0
BAR_HALF = 20


def bar(value: float, half: int = BAR_HALF) -> str:
    """A centred bar for a value in [-1, 1]: ``[     ####|          ]``."""
    v = max(-1.0, min(1.0, value))
    n = round(abs(v) * half)
    left = " " * (half - n) + "#" * n if v < 0 else " " * half
    right = "#" * n + " " * (half - n) if v > 0 else " " * half
    return f"[{left}|{right}]"


def render(sample, info_line: str = "") -> list[str]:
    """The lines of the live display for one sample."""
    names = ("ax", "ay", "az")
    lines = [f"{n}  {v:+.3f} {bar(v)}" for n, v in zip(names, sample.axes, strict=True)]
    flags = []
    if sample.buttons & 1:
        flags.append("clutch")
    if sample.buttons & 2:
        flags.append("dead-man")
    if sample.stale:
        flags.append("STALE")
    lines.append(
        f"buttons {sample.buttons:#06x} {' '.join(flags) or '-'}  seq {sample.seq}  {info_line}"
    )
    return lines


class _DeviceGroup(click.Group):
    """Run standalone (``device()``), map CsaError to ``error: ...`` and exit 2, like
    ``csa`` itself does for its commands."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        try:
            super().main(args, prog_name or "csa device", complete_var, False, **extra)
        except CsaError as exc:
            click.echo(f"error: {one_line(exc.format())}", err=True)
            sys.exit(exc.exit_code)
        except click.exceptions.Abort:
            click.echo("error: interrupted", err=True)
            sys.exit(130)
        except click.ClickException as exc:
            exc.show()
            sys.exit(exc.exit_code)
        except click.exceptions.Exit as exc:
            sys.exit(exc.exit_code)
        sys.exit(0)


def _positive(value: float | None, option: str, hi: float) -> None:
    if value is not None and not (0.0 < value <= hi and math.isfinite(value)):
        raise CsaError(option, f"expected a number in (0, {hi:g}], got {value}")


@click.group("device", cls=_DeviceGroup, context_settings={"help_option_names": ["-h", "--help"]})
def device():
    """Operator input devices: check one live, stream one over UDP, list what is here."""


@device.command("check")
@click.argument("spec", metavar="DEVICE")
@click.option("--profile", type=click.Path(dir_okay=False), help="Device profile (csa.device/1).")
@click.option("--seconds", type=float, help="Stop after this long (default: until Ctrl-C).")
@click.option("--rate", default=200.0, show_default=True, help="Read rate, Hz.")
@click.option("--timeout", default=0.1, show_default=True, help="Stale timeout (udp), s.")
@click.option("--insecure", is_flag=True, help="udp: listen on a non-loopback address "
              "with neither an allow-list nor a key.")  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print only a JSON summary at the end.")
def check_cmd(spec, profile, seconds, rate, timeout, insecure, as_json):
    """Show DEVICE's axes as live bars (udp://HOST:PORT[?allow=HOST,...&key=FILE],
    gamepad[:N], spacemouse[:N], trace:FILE, sine)."""
    from ..core.constants import MAX_WATCHDOG_S
    from .realtime import Pacer
    from .registry import open_device
    from .udp_auth import insecure_url

    if insecure:
        spec = insecure_url(spec, "--insecure")

    _positive(seconds, "--seconds", 1e6)
    _positive(rate, "--rate", 10000.0)
    _positive(timeout, "--timeout", MAX_WATCHDOG_S)
    tty = sys.stdout.isatty() and not as_json
    src = open_device(spec, profile, timeout=timeout)
    lo, hi = [math.inf] * 3, [-math.inf] * 3
    reads = stale = 0
    pacer = Pacer(rate, spin=0.0)
    refresh = 1.0 / REFRESH_HZ if tty else 1.0
    next_draw = 0.0
    drawn = 0
    sample = None
    try:
        while seconds is None or pacer.t < seconds:
            pacer.wait()
            sample = src.read(pacer.t)
            reads += 1
            stale += sample.stale
            if not sample.stale:
                for i, v in enumerate(sample.axes):
                    lo[i], hi[i] = min(lo[i], v), max(hi[i], v)
            if not as_json and pacer.t >= next_draw:
                next_draw = pacer.t + refresh
                lines = render(sample, f"t {pacer.t:7.2f} s")
                if tty and drawn:
                    click.echo(f"\x1b[{drawn}F", nl=False)
                click.echo("\n".join(line + ("\x1b[K" if tty else "") for line in lines))
                drawn = len(lines)
    except KeyboardInterrupt:
        pass
    finally:
        info = src.info()
        src.close()
    summary = {
        "device": spec,
        "seconds": round(pacer.t, 6),
        "reads": reads,
        "stale_reads": stale,
        "min": [None if math.isinf(v) else v for v in lo],
        "max": [None if math.isinf(v) else v for v in hi],
        "last": list(sample.axes) if sample else None,
        "pacing": pacer.summary(),
        "source": info,
    }
    if as_json:
        click.echo(json.dumps(summary, sort_keys=True, default=str))
    else:
        counters = ", ".join(f"{k} {v}" for k, v in info.get("counters", {}).items())
        click.echo(f"{reads} reads in {pacer.t:.2f} s, {stale} stale; {counters}")


@device.command("send")
@click.argument("url")
@click.option(
    "--from",
    "from_spec",
    required=True,
    help="Source: gamepad[:N], spacemouse[:N], trace:FILE or sine[:FREQ].",
)
@click.option("--profile", type=click.Path(dir_okay=False), help="Profile of the source device.")
@click.option("--rate", default=1000.0, show_default=True, help="Datagrams per second.")
@click.option(
    "--seconds",
    type=float,
    help="Stop after this long (default: end of a trace, else until Ctrl-C).",
)
@click.option("--json-datagrams", is_flag=True, help="Send the JSON datagram form.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def send_cmd(url, from_spec, profile, rate, seconds, json_datagrams, as_json):
    """Read a local device and stream it to URL (udp://HOST:PORT) as csa datagrams;
    udp://HOST:PORT?key=FILE sends them signed with the key of FILE."""
    from .realtime import Pacer
    from .registry import device_kind, open_device
    from .udp import UdpSender

    _positive(rate, "--rate", 10000.0)
    _positive(seconds, "--seconds", 1e6)
    if device_kind(from_spec) in ("udp", "keyboard"):
        raise CsaError(
            "--from",
            f"cannot send from '{from_spec}': expected gamepad[:N], "
            "spacemouse[:N], trace:FILE or sine[:FREQ]",
        )
    sender = UdpSender(url, json_form=json_datagrams)
    src = open_device(from_spec, profile)
    duration = seconds if seconds is not None else getattr(src, "duration", math.inf)
    pacer = Pacer(rate)
    skipped = 0
    t0 = time.perf_counter()
    try:
        while True:
            pacer.wait()
            s = src.read(pacer.t)
            if s.stale:
                skipped += 1
            else:
                sender.send(s.axes, s.buttons)
            if pacer.t >= duration:  # the first tick at or after the end is still sent
                break
    except KeyboardInterrupt:
        pass
    finally:
        info = src.info()
        src.close()
        sender.close()
    elapsed = time.perf_counter() - t0
    summary = {
        "url": url,
        "from": from_spec,
        "sent": sender.sent,
        "send_errors": sender.errors,
        "skipped_stale": skipped,
        "seconds": round(elapsed, 6),
        "pacing": pacer.summary(),
        "source": info,
    }
    if as_json:
        click.echo(json.dumps(summary, sort_keys=True, default=str))
    else:
        p = summary["pacing"]
        click.echo(
            f"sent {sender.sent} datagrams to {url} in {elapsed:.2f} s "
            f"({sender.errors} send errors, {p['overruns']} overruns, "
            f"p99 lateness {p['lateness_p99_s'] * 1e3:.3f} ms)"
        )


@device.command("keygen")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Key file to write (mode 0600).")  # fmt: skip
@click.option("--force", is_flag=True, help="Replace an existing key file.")
@click.option("--json", "as_json", is_flag=True, help="Print the outcome as one JSON object.")
def keygen_cmd(output, force, as_json):
    """Write a new random key (csa.key/1) for signed UDP datagrams: the receiver reads
    it with udp://HOST:PORT?key=FILE, the sender with csa device send
    udp://HOST:PORT?key=FILE. Copy it to both machines; keep it mode 0600."""
    from .udp_auth import write_key

    path = write_key(output, force=force)
    if as_json:  # (never the key itself: it is a secret)
        click.echo(json.dumps({"output": str(path), "mode": "0600"}, sort_keys=True))
        return
    click.echo(f"wrote a new key to {path} (mode 0600)")


@device.command("list")
@click.option("--json", "as_json", is_flag=True, help="Print as JSON.")
def list_cmd(as_json):
    """List the joysticks and SpaceMice this machine sees."""
    from .registry import list_devices

    found = list_devices()
    if as_json:
        click.echo(json.dumps(found, sort_keys=True))
        return
    for kind, items in found.items():
        if isinstance(items, str):
            click.echo(f"{kind}: {items}")
        elif not items:
            click.echo(f"{kind}: none found")
        else:
            for i, name in enumerate(items):
                click.echo(f"{kind}:{i}  {name}")
