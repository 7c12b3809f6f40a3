"""A fork server for the long fuzz run (tests/_hostile.py ``run_cli`` with ``VIDFLUID_FUZZ_FORK=1``).

Started once as ``python tests/_zygote.py``: it imports the CLI and every stage (no numba loop
runs here, so no thread pool exists to be inherited), then reads one JSON request per line on
stdin (``args``, ``cwd``, ``env``, ``timeout``) and answers each with one JSON line: it forks, the
child takes the address-space limit, its own stdout/stderr files and environment and runs the
``vidfluid`` command as the console script does, and the server reports the child's exit
status, peak RSS (``wait4``) and wall time, killing it at the timeout. A case then costs its own
work, not the ~1 s of imports a fresh interpreter pays, which is what makes a 2,000-case run fit
a session; the ``make test`` sample keeps the plain subprocess.
"""
from __future__ import annotations

import json
import os
import resource
import sys
import time

import vidfluid_cli.cli.main as cli_main  # noqa: E402
for _m in ("reconstruct", "velocity", "volumize", "simulate", "mesh", "pipeline"):
    __import__(f"vidfluid_cli.stages.{_m}")
for _m in list(cli_main.COMMANDS.values()):
    __import__(f"vidfluid_cli.cli.{_m}")


def _child(req: dict) -> None:
    try:
        os.chdir(req["cwd"])
        os.environ.update(req.get("env") or {})
        limit = int(req["memory_limit"])
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        for fd, name in ((1, ".stdout"), (2, ".stderr")):
            f = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(f, fd)
            os.close(f)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        sys.argv = ["vidfluid", *req["args"]]
        code = 0
        try:
            cli_main.cli.main(args=req["args"], prog_name="vidfluid")
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    except BaseException:  # noqa: BLE001 -- whatever escapes is a failure the test must see
        import traceback
        traceback.print_exc()
        sys.stderr.flush()
        os._exit(99)


def main() -> None:
    for line in sys.stdin:
        req = json.loads(line)
        t0 = time.monotonic()
        pid = os.fork()
        if pid == 0:
            _child(req)
        timed_out = False
        while True:
            got, status, usage = os.wait4(pid, os.WNOHANG)
            if got:
                break
            if time.monotonic() - t0 > req["timeout"]:
                os.kill(pid, 9)
                got, status, usage = os.wait4(pid, 0)
                timed_out = True
                break
            time.sleep(0.005)
        reply = dict(rc=os.waitstatus_to_exitcode(status), max_rss=usage.ru_maxrss * 1024,
                     seconds=time.monotonic() - t0, timed_out=timed_out)
        sys.stdout.write(json.dumps(reply) + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
