#!/usr/bin/env python3
"""Drives headless Chromium over the DevTools protocol (--remote-debugging-pipe) on wall-clock
time: opens a page, copies its console to a log, and waits for the lines named by --until, in
order. After the first of them it can read the page's state back from the DOM (the title and
the body's data-* attributes, as JSON) and after the last take a screenshot.

Why not --dump-dom or --screenshot with --virtual-time-budget: virtual time runs ahead while
the browser compiles the wasm off the main thread, so on a slow machine the budget ran out
before the app's first frame and the DOM held the page as served (CI, stop 17).

Used by scripts/web-test.sh; standard library only. Exits 1 when a line never comes within
--timeout seconds (whatever was logged by then stays in the log).
"""
import argparse
import base64
import json
import os
import re
import subprocess
import sys
import tempfile
import time

STATE_JS = """JSON.stringify({title: document.title,
  data: Object.assign({}, document.body ? document.body.dataset : {})})"""


class Browser:
    def __init__(self, chromium, width, height):
        self.profile = tempfile.mkdtemp(prefix="web-drive-")
        # The browser reads commands from its fd 3 and writes replies and events to its fd 4,
        # each a JSON message ending in NUL.
        command_r, self.to_browser = os.pipe()
        self.from_browser, reply_w = os.pipe()

        def onto_3_and_4():
            # Through fresh descriptors, so that neither dup2 overwrites the other's source.
            a, b = os.dup(command_r), os.dup(reply_w)
            os.dup2(a, 3)
            os.dup2(b, 4)

        flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--enable-unsafe-swiftshader", f"--window-size={width},{height}",
                 f"--user-data-dir={self.profile}", "--remote-debugging-pipe", "about:blank"]
        self.process = subprocess.Popen([chromium, *flags], close_fds=False, preexec_fn=onto_3_and_4,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(command_r)
        os.close(reply_w)
        os.set_blocking(self.from_browser, False)
        self.buffer = b""
        self.next_id = 0
        self.events = []

    def close(self):
        try:
            self.send("Browser.close", wait=False)
        except OSError:
            pass
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
        subprocess.run(["rm", "-rf", self.profile], check=False)

    def _read(self, deadline):
        """The next message from the browser, or None at the deadline."""
        while b"\0" not in self.buffer:
            if time.monotonic() > deadline:
                return None
            try:
                chunk = os.read(self.from_browser, 1 << 20)
            except BlockingIOError:
                time.sleep(0.02)
                continue
            if not chunk:
                raise OSError("the browser closed its DevTools pipe")
            self.buffer += chunk
        message, self.buffer = self.buffer.split(b"\0", 1)
        return json.loads(message)

    def send(self, method, params=None, session=None, wait=True, timeout=60):
        self.next_id += 1
        message = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self.to_browser, json.dumps(message).encode() + b"\0")
        if not wait:
            return None
        deadline = time.monotonic() + timeout
        while True:
            reply = self._read(deadline)
            if reply is None:
                raise TimeoutError(f"no reply to {method} within {timeout} s")
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise OSError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def next_event(self, deadline):
        if self.events:
            return self.events.pop(0)
        return self._read(deadline)


# The keys --press can send: DOM key, DOM code and Windows virtual key code.
KEYS = {"s": ("KeyS", 83), "F11": ("F11", 122)}


def press(browser, session, key):
    code, virtual = KEYS[key]
    for kind in ("rawKeyDown", "keyUp"):
        browser.send("Input.dispatchKeyEvent",
                     {"type": kind, "key": key, "code": code, "windowsVirtualKeyCode": virtual,
                      "nativeVirtualKeyCode": virtual}, session=session)


def console_text(event):
    args = event["params"].get("args", [])
    return " ".join(str(a.get("value", a.get("description", ""))) for a in args)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("url")
    parser.add_argument("--until", action="append", default=[], help="a regex the console must log")
    parser.add_argument("--log", required=True, help="where the console lines go")
    parser.add_argument("--state", help="the DOM's title and data-* (JSON), read after the first --until")
    parser.add_argument("--screenshot", help="a PNG of the page, taken after the last --until")
    parser.add_argument("--press", action="append", default=[], choices=sorted(KEYS),
                        help="a key pressed on the page after the first --until")
    parser.add_argument("--timeout", type=float, default=300)
    parser.add_argument("--chromium", default="chromium")
    parser.add_argument("--size", default="1280x800")
    args = parser.parse_args()
    if args.press and not args.until:
        parser.error("--press needs an --until to wait for first")
    width, height = (int(v) for v in args.size.split("x"))

    browser = Browser(args.chromium, width, height)
    missing = None
    try:
        targets = browser.send("Target.getTargets")["targetInfos"]
        page = next(t for t in targets if t["type"] == "page")
        session = browser.send("Target.attachToTarget", {"targetId": page["targetId"], "flatten": True})["sessionId"]
        browser.send("Runtime.enable", session=session)
        browser.send("Page.enable", session=session)
        browser.send("Emulation.setDeviceMetricsOverride",
                     {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False}, session=session)
        browser.send("Page.navigate", {"url": args.url}, session=session)
        deadline = time.monotonic() + args.timeout
        pending = list(args.until)
        first = True
        with open(args.log, "w", encoding="utf-8") as log:
            while pending:
                event = browser.next_event(deadline)
                if event is None:
                    missing = pending[0]
                    break
                if event.get("method") != "Runtime.consoleAPICalled":
                    continue
                text = console_text(event)
                log.write(text + "\n")
                log.flush()
                if re.search(pending[0], text):
                    pending.pop(0)
                    if first and args.state:
                        result = browser.send("Runtime.evaluate", {"expression": STATE_JS, "returnByValue": True},
                                              session=session)
                        with open(args.state, "w", encoding="utf-8") as f:
                            f.write(result["result"]["value"])
                    if first:
                        for key in args.press:
                            press(browser, session, key)
                    first = False
        if missing is None and args.screenshot:
            shot = browser.send("Page.captureScreenshot", {"format": "png"}, session=session)
            with open(args.screenshot, "wb") as f:
                f.write(base64.b64decode(shot["data"]))
    finally:
        browser.close()
    if missing is not None:
        print(f"web-drive: the console never logged /{missing}/ within {args.timeout:.0f} s", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
