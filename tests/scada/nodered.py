"""Install and run Node-RED 4.1.x (from npm) for the SCADA client tests."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

NODE_RED_SPEC = "node-red@4.1.x"  # 5.x needs Node 22; this machine has Node 20
CACHE = Path(os.environ.get("POLEWATCH_NODE_RED_DIR", Path.home() / ".cache" / "polewatch" / "node-red"))


def _registry_reachable() -> bool:
    try:
        return subprocess.run(["npm", "ping"], capture_output=True, text=True, timeout=60).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def node_red_bin() -> Path | str:
    """Path of the node-red launcher, installing it into the cache once; or the reason it cannot be
    installed here (no node/npm, or no cache and no npm registry to install from). Where it can be
    installed, a failing install is an error, not a skip."""
    if shutil.which("npm") is None or shutil.which("node") is None:
        return "npm/node are not installed: Node-RED cannot be installed here"
    launcher = CACHE / "node_modules" / ".bin" / "node-red"
    if not launcher.exists():
        if not _registry_reachable():
            return (f"no Node-RED in {CACHE} and the npm registry is unreachable (`npm ping` failed): "
                    f"cannot install {NODE_RED_SPEC}")
        CACHE.mkdir(parents=True, exist_ok=True)
        proc = subprocess.run(
            ["npm", "install", "--no-audit", "--no-fund", "--loglevel=error", "--prefix", str(CACHE), NODE_RED_SPEC],
            capture_output=True, text=True, timeout=600,
        )
        if proc.returncode != 0 or not launcher.exists():
            raise RuntimeError(f"npm install {NODE_RED_SPEC} failed: {proc.stderr[-2000:]}")
    return launcher


def scada_flow(api: str, token: str, out_file: Path) -> list[dict]:
    """A flow a plant integrator would build: poll REST state every 0.5 s, listen to the alarm WebSocket,
    append both as JSON lines to ``out_file``."""
    # last_event_id=0: the stream starts at the first event, so an alarm raised before the client has
    # connected still reaches it (no race between the connection and the alarm); token in a header, never in the URL
    ws = api.replace("http://", "ws://") + "/api/v1/stream/alarms/ws?last_event_id=0"
    return [
        {"id": "tab", "type": "tab", "label": "PoleWatch SCADA"},
        {"id": "tick", "type": "inject", "z": "tab", "repeat": "0.5", "once": True, "onceDelay": "0.1",
         "payload": "", "payloadType": "date", "topic": "", "wires": [["prep"]]},
        {"id": "prep", "type": "function", "z": "tab",
         "func": (f"msg.url = '{api}/api/v1/state'; msg.payload = ''; "
                  f"msg.headers = {{Authorization: 'Bearer {token}'}}; return msg;"),
         "outputs": 1, "wires": [["poll"]]},
        {"id": "poll", "type": "http request", "z": "tab", "method": "GET", "ret": "obj", "url": "", "paytoqs": "ignore",
         "wires": [["fmt_state"]]},
        {"id": "fmt_state", "type": "function", "z": "tab", "outputs": 1,
         "func": "msg.payload = JSON.stringify({kind: 'state', status: msg.statusCode, body: msg.payload}) + '\\n'; return msg;",
         "wires": [["out"]]},
        {"id": "alarms", "type": "websocket in", "z": "tab", "server": "", "client": "wscl", "wires": [["fmt_alarm"]]},
        {"id": "wscl", "type": "websocket-client", "path": ws, "tls": "", "wholemsg": "false", "hb": "0",
         "subprotocol": "",
         "headers": [{"keyType": "other", "keyValue": "Authorization", "valueType": "other", "valueValue": f"Bearer {token}"}]},
        {"id": "fmt_alarm", "type": "function", "z": "tab", "outputs": 1,
         "func": "msg.payload = JSON.stringify({kind: 'alarm', body: JSON.parse(msg.payload)}) + '\\n'; return msg;",
         "wires": [["out"]]},
        {"id": "out", "type": "file", "z": "tab", "filename": str(out_file), "filenameType": "str",
         "appendNewline": False, "createDir": True, "overwriteFile": "false", "encoding": "utf8", "wires": []},
    ]
