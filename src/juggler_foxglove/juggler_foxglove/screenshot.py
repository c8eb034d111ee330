"""A screenshot of the juggler's Foxglove layout, drawn by real Foxglove panels, headless.

    python -m juggler_foxglove.screenshot RUN.mcap --window 20 --at 12 --settle 900 \
        --out docs/img/foxglove_layout.png

What runs: Foxglove Studio's own web app (``@foxglove/studio-base`` 1.48.0 from npm, the last
open-source Studio published there, MPL-2.0; its prebuilt UMD bundle with React 17) in Debian's
``chromium`` (``apt-get install chromium``), headless, WebGL on SwiftShader. The page is served
from 127.0.0.1 with the bag beside it; Studio opens the bag as a "Remote file" data source
(deep link ``?ds=remote-file&ds.url=...``, HTTP range requests), seeks to ``--at`` seconds
(``&time=``) and shows the layout, which the page hands to Studio's layout storage. The picture
is taken ``--settle`` seconds later (the DevTools protocol over ``--remote-debugging-pipe``):
Studio loads the plots' topics over the whole bag in the background and does not say when it is
done. ``--window S`` first copies S seconds from the ball's release (:func:`excerpt`).

The layout: ``config/foxglove/juggler.json`` is written by foxglove-sdk's layout types (the
current Foxglove app's format: nested ``split`` containers with proportions). Studio 1.48 reads
the older format (``configById`` and a binary ``mosaic`` tree), so :func:`studio_layout` walks
the file's tree and writes it in that format: each split of n items becomes n-1 nested binary
splits with the same proportions, each panel keeps its config and title; the panel type names
differ (:data:`STUDIO_PANEL_TYPES`), and Studio's image panel names its topic ``cameraTopic``.

Nothing here needs ROS. The Studio bundle is fetched once with ``npm pack`` into ``--studio``
(default ``~/.cache/juggler/foxglove-studio``).
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import datetime as dt
import fcntl
import http.server
import json
import logging
import os
import select
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
from pathlib import Path

from juggler_core.errors import JugglerError

LOG = logging.getLogger(__name__)

#: The npm packages of the page, pinned: Studio's web bundle and the React it was built for.
STUDIO_PACKAGES = ("@foxglove/studio-base@1.48.0", "react@17.0.2", "react-dom@17.0.2")
#: foxglove-sdk layout panel type -> Studio 1.48 panel type (1.48's "Image" panel is an
#: experiment that stays blank on these bags; its stable image panel is "ImageViewPanel").
STUDIO_PANEL_TYPES = {"ThreeDee": "3D", "Image": "ImageViewPanel", "Plot": "Plot",
                      "DiagnosticsSummary": "DiagnosticSummary"}
LAYOUT_ID = "juggler"


class ScreenshotError(JugglerError):
    """The layout, the bag, the browser or the Studio bundle is not usable (exit 2)."""


def studio_layout(layout: dict) -> dict:
    """Studio 1.48's LayoutData of a foxglove-sdk layout (``{"content": tree}``).

    Returns ``{"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}``:
    ``configById`` maps ``Type!n`` to the panel's config with its title as
    ``foxglovePanelTitle``; ``layout`` is the mosaic tree (a panel id, or ``{"direction",
    "first", "second", "splitPercentage"}``). ScreenshotError for a tree without panels, an
    unknown node or panel type.
    """
    config_by_id: dict[str, dict] = {}

    def panel(node: dict) -> str:
        kind = node.get("panelType")
        if kind not in STUDIO_PANEL_TYPES:
            raise ScreenshotError(f"panel type {kind!r} has no Studio 1.48 panel "
                                  f"(known: {', '.join(STUDIO_PANEL_TYPES)})")
        panel_id = f"{STUDIO_PANEL_TYPES[kind]}!{len(config_by_id)}"
        config = dict(node.get("config") or {})
        if kind == "Plot":  # Studio 1.48 draws a series only when it is enabled
            config["paths"] = [{"enabled": True, **p} for p in config.get("paths", [])]
        if kind == "Image":  # ImageViewPanel names its topic cameraTopic
            config["cameraTopic"] = config.get("imageMode", {}).get("imageTopic", "")
        if kind == "DiagnosticsSummary":
            config.setdefault("topicToRender", "/diagnostics")
        if node.get("title"):
            config["foxglovePanelTitle"] = node["title"]
        config_by_id[panel_id] = config
        return panel_id

    def walk(node: object) -> str | dict:
        if not isinstance(node, dict):
            raise ScreenshotError(f"layout node is not an object: {node!r:.60}")
        if node.get("type") == "panel":
            return panel(node)
        if node.get("type") != "split":
            raise ScreenshotError(f"layout node type {node.get('type')!r} is neither "
                                  "'panel' nor 'split'")
        items = node.get("items") or []
        if not items:
            raise ScreenshotError("a split of the layout has no items")
        children = [(float(item.get("proportion", 1.0)), walk(item.get("content")))
                    for item in items]
        return nest(node.get("direction", "row"), children)

    def nest(direction: str, children: list[tuple[float, str | dict]]) -> str | dict:
        if len(children) == 1:
            return children[0][1]
        first, rest = children[0], children[1:]
        total = first[0] + sum(p for p, _ in rest)
        return {"direction": direction, "first": first[1], "second": nest(direction, rest),
                "splitPercentage": 100.0 * first[0] / total}

    content = layout.get("content") if isinstance(layout, dict) else None
    if content is None:
        raise ScreenshotError("the layout has no 'content'")
    tree = walk(content)
    return {"configById": config_by_id, "layout": tree, "globalVariables": {},
            "userNodes": {}, "playbackConfig": {"speed": 1.0}}


def load_layout(path: str | os.PathLike) -> dict:
    """The layout file's JSON; ScreenshotError when it is missing or not JSON."""
    try:
        return json.loads(Path(path).read_text())
    except OSError as error:
        raise ScreenshotError(f"cannot read the layout {path}: {error.strerror or error}") \
            from None
    except ValueError as error:
        raise ScreenshotError(f"the layout {path} is not JSON: {error}") from None


PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>loading</title>
<style>.MuiTooltip-popper { display: none !important; }</style></head>
<body style="margin:0"><div id="root" style="width:100vw;height:100vh"></div>
<script src="react.production.min.js"></script>
<script src="react-dom.production.min.js"></script>
<script>window.react = React; window["react-dom"] = ReactDOM;</script>
<script src="assets/index.js"></script>
<script>
const layoutData = __LAYOUT__;
const settings = new Map([["telemetry.telemetryEnabled", false],
  ["telemetry.crashReportingEnabled", false], ["enableNewImagePanel", true],
  ["ui.open-dialog-startup", false], ["hideSignInPrompt", true]]);
const appConfiguration = {
  get: (key) => settings.get(key), set: async (key, value) => { settings.set(key, value); },
  addChangeListener() {}, removeChangeListener() {} };
const layouts = new Map([["__ID__", { id: "__ID__", name: "juggler", permission: "CREATOR_WRITE",
  baseline: { data: layoutData, savedAt: "__SAVED__" }, working: undefined,
  syncInfo: undefined }]]);
const layoutStorage = {
  list: async () => [...layouts.values()], get: async (ns, id) => layouts.get(id),
  put: async (ns, layout) => { layouts.set(layout.id, layout); return layout; },
  delete: async (ns, id) => { layouts.delete(id); }, importLayouts: async () => {} };
self.initI18n().then(() => {
  ReactDOM.render(React.createElement(self.App, {
    deepLinks: [location.href], appConfiguration, layoutStorage, extensionLoaders: [],
    dataSources: [new self.RemoteDataSourceFactory()], enableGlobalCss: true }),
    document.getElementById("root"));
  });
</script></body></html>
"""


def ensure_studio(directory: Path) -> Path:
    """``directory`` holding Studio's ``assets/`` and the React UMD files; fetched with
    ``npm pack`` (the registry) the first time. ScreenshotError when npm is missing or fails."""
    marker = directory / "assets" / "index.js"
    if marker.exists():
        return directory
    npm = shutil.which("npm")
    if npm is None:
        raise ScreenshotError("npm is not installed: it fetches Foxglove Studio's bundle "
                              f"({', '.join(STUDIO_PACKAGES)})")
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=directory) as scratch:
        done = subprocess.run([npm, "pack", "--silent", *STUDIO_PACKAGES], cwd=scratch,
                              capture_output=True, text=True, timeout=600, check=False)
        if done.returncode:
            raise ScreenshotError(f"npm pack {' '.join(STUDIO_PACKAGES)} failed: "
                                  f"{done.stderr.strip().splitlines()[-1:] or done.returncode}")
        for name in done.stdout.split():
            with tarfile.open(Path(scratch) / name) as archive:
                archive.extractall(Path(scratch) / name.removesuffix(".tgz"),
                                   filter="data")
        root = Path(scratch)
        for name in ("react.production.min.js", "react-dom.production.min.js"):
            found = next(root.glob(f"react*/package/umd/{name}"))
            shutil.copy(found, directory / name)
        studio = next(root.glob("foxglove-studio-base*/package/assets"))
        shutil.copytree(studio, directory / "assets", dirs_exist_ok=True)
    return directory


class _RangeHandler(http.server.SimpleHTTPRequestHandler):
    """Static files with single HTTP range requests (Studio reads remote MCAP by ranges)."""

    def log_message(self, format: str, *args: object) -> None:
        LOG.debug(format, *args)

    def send_head(self):
        header = self.headers.get("Range")
        path = Path(self.translate_path(self.path))
        if not header or not header.startswith("bytes=") or not path.is_file():
            return super().send_head()
        size = path.stat().st_size
        first, _, last = header.removeprefix("bytes=").partition("-")
        start = int(first) if first else max(size - int(last), 0)
        end = min(int(last), size - 1) if first and last else size - 1
        if start >= size or start > end:
            self.send_error(416, "range not satisfiable")
            return None
        handle = open(path, "rb")  # noqa: SIM115 - closed by copyfile's caller
        handle.seek(start)
        self.send_response(206)
        self.send_header("Content-Type", self.guess_type(str(path)))
        self.send_header("Accept-Ranges", "bytes")
        self.send_header("Content-Range", f"bytes {start}-{end}/{size}")
        self.send_header("Content-Length", str(end - start + 1))
        self.end_headers()
        self._remaining = end - start + 1
        return handle

    def copyfile(self, source, outputfile) -> None:
        remaining = getattr(self, "_remaining", None)
        if remaining is None:
            super().copyfile(source, outputfile)
            return
        while remaining > 0:
            block = source.read(min(remaining, 1 << 16))
            if not block:
                break
            outputfile.write(block)
            remaining -= len(block)
        self._remaining = None

    def end_headers(self) -> None:
        self.send_header("Accept-Ranges", "bytes")
        super().end_headers()


class _Server(http.server.ThreadingHTTPServer):
    """The page's server on 127.0.0.1; a browser closing a connection mid-reply is no error."""

    daemon_threads = True

    def handle_error(self, request: object, client_address: object) -> None:
        LOG.debug("connection from %s ended mid-reply: %s", client_address,
                  sys.exc_info()[1])


class _DevTools:
    """Chromium's DevTools protocol over ``--remote-debugging-pipe`` (fd 3 in, fd 4 out;
    NUL-terminated JSON), one page session."""

    def __init__(self, executable: str, size: tuple[int, int]) -> None:
        reads, self._write = os.pipe()
        self._read, writes = os.pipe()
        # above 10, so that moving them onto 3 and 4 in the child overwrites neither
        to_browser, from_browser = (fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in (reads, writes))
        os.close(reads)
        os.close(writes)
        self._profile = tempfile.TemporaryDirectory(ignore_cleanup_errors=True)
        command = [executable, "--headless=new", "--no-sandbox", "--disable-gpu",
                   "--enable-unsafe-swiftshader", "--hide-scrollbars", "--mute-audio",
                   "--no-first-run", f"--user-data-dir={self._profile.name}",
                   f"--window-size={size[0]},{size[1]}", "--remote-debugging-pipe"]
        self._process = subprocess.Popen(
            command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, pass_fds=(3, 4), start_new_session=True,
            preexec_fn=lambda: (
                os.dup2(to_browser, 3), os.dup2(from_browser, 4)))
        os.close(to_browser)
        os.close(from_browser)
        self._buffer = b""
        self._next_id = 0
        self.session = None

    def call(self, method: str, timeout: float = 60.0, **params: object) -> dict:
        """Send one command (to the page session once attached); its result."""
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params}
        if self.session is not None and not method.startswith("Target."):
            message["sessionId"] = self.session
        os.write(self._write, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            while b"\0" not in self._buffer:
                ready, _, _ = select.select([self._read], [], [], deadline - time.monotonic())
                if not ready:
                    break
                chunk = os.read(self._read, 1 << 20)
                if not chunk:
                    raise ScreenshotError("the browser closed the DevTools pipe")
                self._buffer += chunk
            if b"\0" not in self._buffer:
                break
            text, _, self._buffer = self._buffer.partition(b"\0")
            reply = json.loads(text)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise ScreenshotError(f"DevTools {method}: {reply['error'].get('message')}")
                return reply.get("result", {})
        raise ScreenshotError(f"DevTools {method}: no answer in {timeout:.0f} s")

    def close(self) -> None:
        """End the browser (Browser.close, then SIGTERM and SIGKILL to its process group, the
        one it was started in) and close the pipe."""
        with contextlib.suppress(ScreenshotError, OSError):
            self.call("Browser.close", timeout=10)
        for signal_number in (signal.SIGTERM, signal.SIGKILL):
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._process.wait(timeout=10)
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self._process.pid, signal_number)
        self._process.wait()
        os.close(self._write)
        os.close(self._read)
        self._profile.cleanup()


#: What still waits on the page: panels without data, a source still opening.
_WAITING = r"""(() => { const text = document.body ? document.body.innerText : "";
  return ["Waiting for", "Loading"].filter((word) => text.includes(word)); })()"""


def _capture(executable: str, url: str, size: tuple[int, int], settle_s: float) -> bytes:
    """PNG bytes of ``url`` in headless ``executable`` ``settle_s`` s after it opened (the
    plots load the whole bag meanwhile), the left sidebar closed."""
    browser = _DevTools(executable, size)
    try:
        target = browser.call("Target.createTarget", url="about:blank")["targetId"]
        browser.session = browser.call("Target.attachToTarget", targetId=target,
                                       flatten=True)["sessionId"]
        browser.call("Emulation.setDeviceMetricsOverride", width=size[0], height=size[1],
                     deviceScaleFactor=1, mobile=False)
        browser.call("Page.navigate", url=url)
        # Studio reads the plots' topics over the whole bag in the background and says nothing
        # when it is done: wait settle_s, then say what still waits
        time.sleep(settle_s)
        waiting = browser.call("Runtime.evaluate", expression=_WAITING,
                               returnByValue=True).get("result", {}).get("value") or []
        if waiting:
            LOG.warning("after %.0f s the page still shows %s", settle_s, ", ".join(waiting))
        # close the left sidebar (the data source's details) so that the panels fill the window
        browser.call("Runtime.evaluate", expression=(
            'document.querySelector(\'[data-sidebar-key="connection"]\')?.click()'))
        time.sleep(8.0)
        shot = browser.call("Page.captureScreenshot", format="png", timeout=120)
        return base64.b64decode(shot["data"])
    finally:
        browser.close()


def excerpt(bag: Path, out: Path, seconds: float, *, start_topic: str = "/ball/ground_truth"
            ) -> Path:
    """Copy ``seconds`` of ``bag`` into ``out`` from the first ``start_topic`` message (the
    ball's release; the bag's start when the topic is absent), every topic, with the image
    messages (``sensor_msgs/msg/Image``) in chunks of their own after the others (the chunks
    overlap in time, which MCAP allows), so that a reader that wants no image reads no image
    chunk: Studio's plots then load without reading the images."""
    from juggler_bag.reader import BagReader
    from juggler_bag.writer import BagWriter

    if seconds <= 0:
        raise ScreenshotError(f"--window must be positive, not {seconds}")
    with BagReader(bag) as reader:
        if reader.start_time is None:
            raise ScreenshotError(f"{bag} has no messages")
        first = next(iter(reader.messages([start_topic])), None) \
            if start_topic in reader.topics else None
        start = reader.start_time if first is None else first.log_time
        end = start + round(seconds * 1e9)
        images = [name for name, info in reader.topics.items()
                  if info.type == "sensor_msgs/msg/Image"]
        others = [name for name in reader.topics if name not in images]
        with BagWriter(out) as writer:
            for info in reader.topics.values():
                writer.add_topic(info.name, info.type, list(info.offered_qos))
            for group in (others, images):
                for message in reader.messages(group, start_time=start, end_time=end):
                    writer.write(message.topic, message.data, message.log_time,
                                 message.publish_time)
                writer.flush()  # end the chunk: the images start a chunk of their own
    return out


def _save_small(png: bytes, out: Path) -> None:
    """Write ``png`` to ``out`` with a 256-colour palette (Pillow, matplotlib's dependency):
    Studio's flat panels lose nothing visible, and the file is a third of the size."""
    import io

    from PIL import Image

    with Image.open(io.BytesIO(png)) as picture:
        picture.convert("RGB").quantize(colors=256).save(out, optimize=True)


def bag_start(bag: Path) -> dt.datetime:
    """The first message's log time of ``bag`` (UTC)."""
    from juggler_bag.reader import BagReader

    with BagReader(bag) as reader:
        if reader.start_time is None:
            raise ScreenshotError(f"{bag} has no messages")
        return dt.datetime.fromtimestamp(reader.start_time * 1e-9, tz=dt.UTC)


def screenshot(bag: str | os.PathLike, layout_path: str | os.PathLike, out: str | os.PathLike,
               *, at: float, studio: Path, size: tuple[int, int] = (1600, 1000),
               settle_s: float = 60.0, browser: str = "chromium") -> Path:
    """Write ``out`` (PNG): Studio showing ``layout_path`` on ``bag`` at ``at`` s from its
    first message. ScreenshotError for a missing bag, layout or browser, or no picture."""
    bag, out = Path(bag), Path(out)
    if not bag.is_file():
        raise ScreenshotError(f"no bag {bag}")
    data = studio_layout(load_layout(layout_path))
    executable = shutil.which(browser)
    if executable is None:
        raise ScreenshotError(f"no {browser} on PATH (Debian: apt-get install chromium)")
    moment = bag_start(bag) + dt.timedelta(seconds=at)
    studio = ensure_studio(studio.resolve())
    with tempfile.TemporaryDirectory() as site_name:
        site = Path(site_name)
        for name in ("assets", "react.production.min.js", "react-dom.production.min.js"):
            (site / name).symlink_to(studio / name)
        (site / "run.mcap").symlink_to(bag.resolve())
        saved = dt.datetime.now(tz=dt.UTC).isoformat()
        (site / "index.html").write_text(PAGE.replace("__LAYOUT__", json.dumps(data))
                                         .replace("__ID__", LAYOUT_ID)
                                         .replace("__SAVED__", saved))
        handler = lambda *a, **k: _RangeHandler(*a, directory=str(site), **k)  # noqa: E731
        server = _Server(("127.0.0.1", 0), handler)
        thread = threading.Thread(target=server.serve_forever, daemon=True)
        thread.start()
        try:
            base = f"http://127.0.0.1:{server.server_address[1]}"
            stamp = moment.strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"
            url = (f"{base}/index.html?ds=remote-file&ds.url={base}/run.mcap"
                   f"&layoutId={LAYOUT_ID}&time={stamp}")
            out.parent.mkdir(parents=True, exist_ok=True)
            _save_small(_capture(executable, url, size, settle_s), out)
        finally:
            server.shutdown()
            server.server_close()
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m juggler_foxglove.screenshot BAG --out PNG``; exit 2 with one line on error."""
    parser = argparse.ArgumentParser(prog="python -m juggler_foxglove.screenshot",
                                     usage=argparse.SUPPRESS,  # an argparse error: one line
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", metavar="FILE.mcap", nargs="?")
    parser.add_argument("--out", metavar="FILE.png", help="the picture (needs FILE.mcap)")
    parser.add_argument("--studio-layout", metavar="FILE.json",
                        help="write the layout in Studio 1.x / Lichtblick's format (their "
                             "Import from file), no picture")
    parser.add_argument("--layout", default="config/foxglove/juggler.json")
    parser.add_argument("--at", type=float, default=15.0,
                        help="seconds from the bag's first message to show (default 15)")
    parser.add_argument("--window", type=float, default=None, metavar="S",
                        help="show S seconds from the ball's release (a copy of the bag with "
                             "the images in chunks of their own; --at counts from the release)")
    parser.add_argument("--size", default="1600x1000", help="window WIDTHxHEIGHT in pixels")
    parser.add_argument("--settle", type=float, default=60.0,
                        help="seconds Studio has to load the bag before the picture (default 60)")
    parser.add_argument("--studio", type=Path,
                        default=Path.home() / ".cache" / "juggler" / "foxglove-studio")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        if args.studio_layout:
            data = studio_layout(load_layout(args.layout))
            Path(args.studio_layout).write_text(json.dumps(data, indent=2) + "\n")
            LOG.info("%s", args.studio_layout)
            return 0
        if args.bag is None or args.out is None:
            raise ScreenshotError("give FILE.mcap and --out FILE.png (or --studio-layout)")
        width, _, height = args.size.partition("x")
        with tempfile.TemporaryDirectory() as scratch:
            bag = Path(args.bag)
            if args.window is not None:
                if not bag.is_file():
                    raise ScreenshotError(f"no bag {bag}")
                bag = excerpt(bag, Path(scratch) / "window.mcap", args.window)
            out = screenshot(bag, args.layout, args.out, at=args.at, studio=args.studio,
                             size=(int(width), int(height)), settle_s=args.settle)
    except (JugglerError, ValueError, OSError) as error:
        sys.stderr.write(f"screenshot: error: {' '.join(str(error).splitlines())}\n")
        return 2
    LOG.info("%s", out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
