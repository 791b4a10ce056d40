#!/usr/bin/env python3
"""A Foxglove WebSocket client (subprotocol foxglove.sdk.v1) for momac's live-view tests.

Written from the protocol's description, independently of the server: it decodes protobuf
messages with the descriptors the server advertises (google.protobuf's descriptor pool) and
validates JSON messages against the JSON schemas it advertises (jsonschema). Each subcommand
prints one JSON object on stdout; a failed expectation exits 1 with the reason on stderr.

  watch   --url U --expect TOPICS.json --seconds S   advertise, subscribe, decode, latency
  set     --url U NAME=JSON [NAME=JSON ...]          setParameters, wait for the answer
  call    --url U --service NAME                      callService, wait for the response
  stall   --url U --seconds S                         subscribe to everything, stop reading
  load    --url U --viewers N --seconds S [--jpeg]    N viewers of a typical layout
  hostile --url U                                     garbage, unknown ops, 64 MB, 200 conns
"""
import argparse
import base64
import json
import socket
import struct
import sys
import time

import jsonschema
import websocket
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SUBPROTOCOL = "foxglove.sdk.v1"


def fail(msg):
    print(msg, file=sys.stderr)
    sys.exit(1)


def connect(url, timeout=10.0):
    ws = websocket.create_connection(url, subprotocols=[SUBPROTOCOL], timeout=timeout,
                                     enable_multithread=True)
    got = ws.getsubprotocol() if hasattr(ws, "getsubprotocol") else ws.subprotocol
    if got != SUBPROTOCOL:
        fail(f"server chose subprotocol {got!r}, not {SUBPROTOCOL}")
    return ws


class Session:
    """One connection: serverInfo, the advertised channels and services, subscriptions."""

    def __init__(self, url):
        self.ws = connect(url)
        self.server_info = None
        self.channels = {}      # id -> channel
        self.services = {}      # name -> service
        self.statuses = []
        self.texts = []         # other text messages
        self.binary = []        # (opcode, bytes)
        self.subs = {}          # subscription id -> channel id

    def pump(self, until, deadline):
        """Reads messages until `until()` or the deadline."""
        while not until():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.ws.settimeout(left)
            try:
                opcode, data = self.ws.recv_data()
            except websocket.WebSocketTimeoutException:
                return False
            self.handle(opcode, data)
        return True

    def handle(self, opcode, data):
        if opcode == websocket.ABNF.OPCODE_TEXT:
            m = json.loads(data)
            op = m.get("op")
            if op == "serverInfo":
                self.server_info = m
            elif op == "advertise":
                for c in m["channels"]:
                    self.channels[c["id"]] = c
            elif op == "unadvertise":
                for i in m["channelIds"]:
                    self.channels.pop(i, None)
            elif op == "advertiseServices":
                for s in m["services"]:
                    self.services[s["name"]] = s
            elif op == "status":
                self.statuses.append(m)
            else:
                self.texts.append(m)
        elif opcode == websocket.ABNF.OPCODE_BINARY:
            self.binary.append((data[0], bytes(data[1:]), time.time_ns()))

    def handshake(self):
        if not self.pump(lambda: self.server_info is not None and self.channels, time.monotonic() + 10):
            fail("no serverInfo and advertise within 10 s")
        # Advertisements may come in several messages; take what arrives in a moment.
        self.pump(lambda: False, time.monotonic() + 0.5)

    def channel(self, topic):
        for c in self.channels.values():
            if c["topic"] == topic:
                return c
        fail(f"{topic} is not advertised (advertised: {sorted(c['topic'] for c in self.channels.values())})")

    def subscribe(self, topics):
        subs = []
        for t in topics:
            sid = len(self.subs) + 1
            self.subs[sid] = self.channel(t)["id"]
            subs.append({"id": sid, "channelId": self.subs[sid]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        return {t: s["id"] for t, s in zip(topics, subs)}

    def messages(self):
        """(subscription id, log time ns, payload, received ns) of the message data so far."""
        out = []
        for op, data, rx in self.binary:
            if op == 1:
                sid, log_ns = struct.unpack_from("<IQ", data, 0)
                out.append((sid, log_ns, data[12:], rx))
        return out


def protobuf_class(channel):
    if channel.get("schemaEncoding", channel.get("encoding")) != "protobuf":
        fail(f"{channel['topic']}: schema encoding {channel.get('schemaEncoding')!r}, not protobuf")
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def percentile(xs, p):
    xs = sorted(xs)
    if not xs:
        return None
    k = min(len(xs) - 1, max(0, int(round(p / 100.0 * (len(xs) - 1)))))
    return xs[k]


def cmd_watch(a):
    expect = json.load(open(a.expect))
    s = Session(a.url)
    s.handshake()
    advertised = {c["topic"]: c for c in s.channels.values()}
    for topic, schema_name in expect.items():
        c = advertised.get(topic)
        if c is None:
            fail(f"{topic} (from the recording's topic table) is not advertised")
        if c["schemaName"] != schema_name:
            fail(f"{topic}: advertised schema {c['schemaName']!r}, the recording's is {schema_name!r}")
    topics = [a.image, a.image + "/compressed", a.annotations, "/vision/estimate"]
    sids = s.subscribe(topics)
    by_sid = {v: k for k, v in sids.items()}
    s.pump(lambda: False, time.monotonic() + a.seconds)
    image_cls = protobuf_class(advertised[a.image])
    jpeg_cls = protobuf_class(advertised[a.image + "/compressed"])
    ann_cls = protobuf_class(advertised[a.annotations])
    est_schema = json.loads(advertised["/vision/estimate"]["schema"])
    counts = {t: 0 for t in topics}
    latency_ms = []
    image = None
    jpeg_bytes = []
    annotations = None
    valid_estimates = 0
    for sid, log_ns, payload, rx in s.messages():
        t = by_sid.get(sid)
        if t is None:
            continue
        counts[t] += 1
        if t == a.image:
            img = image_cls.FromString(payload)
            if img.encoding != "mono8" or len(img.data) != img.step * img.height:
                fail(f"bad image: {img.encoding} {img.width}x{img.height} step {img.step}, {len(img.data)} bytes")
            stamp = img.timestamp.seconds * 10**9 + img.timestamp.nanos
            latency_ms.append((rx - stamp) / 1e6)
            image = {"width": img.width, "height": img.height, "frame_id": img.frame_id,
                     "max_px": max(img.data), "mean_px": sum(img.data) / len(img.data)}
        elif t == a.image + "/compressed":
            j = jpeg_cls.FromString(payload)
            if j.format != "jpeg" or j.data[:2] != b"\xff\xd8":
                fail(f"bad JPEG: format {j.format!r}, starts {j.data[:2]!r}")
            jpeg_bytes.append(len(j.data))
        elif t == a.annotations:
            an = ann_cls.FromString(payload)
            annotations = {"points": len(an.points), "texts": [x.text for x in an.texts],
                           "types": sorted({p.type for p in an.points})}
        else:
            m = json.loads(payload)
            jsonschema.validate(m, est_schema)
            valid_estimates += 1
    for t in topics:
        if counts[t] == 0:
            fail(f"no message on {t} in {a.seconds} s (counts {counts})")
    print(json.dumps({
        "server": s.server_info.get("name"),
        "capabilities": s.server_info.get("capabilities", []),
        "services": sorted(s.services),
        "advertised": len(advertised),
        "counts": counts,
        "image": image,
        "annotations": annotations,
        "estimates_valid": valid_estimates,
        "jpeg_bytes_median": percentile(jpeg_bytes, 50),
        "latency_ms_p50": percentile(latency_ms, 50),
        "latency_ms_p99": percentile(latency_ms, 99),
        "latency_samples": len(latency_ms),
    }))


def cmd_set(a):
    s = Session(a.url)
    s.handshake()
    params = []
    for kv in a.assign:
        name, value = kv.split("=", 1)
        params.append({"name": name, "value": json.loads(value)})
    s.ws.send(json.dumps({"op": "setParameters", "parameters": params, "id": "set-1"}))
    answer = []
    ok = s.pump(lambda: any(m.get("op") == "parameterValues" and m.get("id") == "set-1"
                            for m in s.texts) and (answer.append(1) or True),
                time.monotonic() + a.timeout)
    # Statuses may trail the answer by a moment.
    s.pump(lambda: False, time.monotonic() + 0.3)
    values = [m for m in s.texts if m.get("op") == "parameterValues" and m.get("id") == "set-1"]
    print(json.dumps({
        "answered": ok,
        "parameters": values[0]["parameters"] if values else [],
        "statuses": [m["message"] for m in s.statuses],
    }))


def cmd_call(a):
    s = Session(a.url)
    s.handshake()
    s.pump(lambda: a.service in s.services, time.monotonic() + 3)
    svc = s.services.get(a.service)
    if svc is None:
        print(json.dumps({"advertised": False, "services": sorted(s.services)}))
        return
    if a.on_stdin:
        # Connected and ready: the caller says when (a warm client adds no start-up delay).
        print("ready", flush=True)
        sys.stdin.readline()
    call_id = 7
    enc = b"json"
    s.ws.send_binary(struct.pack("<BIII", 2, svc["id"], call_id, len(enc)) + enc + b"{}")
    t0 = time.monotonic()
    result = {}

    def answered():
        for op, data, _ in s.binary:
            if op == 3:
                sid, cid, elen = struct.unpack_from("<III", data, 0)
                if cid == call_id:
                    result["ok"] = True
                    result["payload"] = data[12 + elen:].decode()
                    return True
        for m in s.texts:
            if m.get("op") == "serviceCallFailure" and m.get("callId") == call_id:
                result["ok"] = False
                result["message"] = m.get("message")
                return True
        return False

    s.pump(answered, time.monotonic() + a.timeout)
    result["advertised"] = True
    result["answer_ms"] = (time.monotonic() - t0) * 1e3
    print(json.dumps(result))


def cmd_stall(a):
    s = Session(a.url)
    s.handshake()
    s.subscribe([c["topic"] for c in s.channels.values()])
    # Stop reading: the socket's buffers fill and the server must drop, not wait.
    s.ws.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    time.sleep(a.seconds)
    s.ws.close()
    print(json.dumps({"stalled_s": a.seconds}))


def cmd_load(a):
    """N viewers of a typical layout (both images as JPEG or raw, their annotations, the
    estimate, telemetry, the frame tree and scene) for S seconds; what each received."""
    import threading
    topics = ["/camera/left/annotations", "/camera/right/annotations", "/vision/estimate",
              "/robot/telemetry", "/control/command", "/tf", "/scene"]
    suffix = "/compressed" if a.jpeg else ""
    topics += ["/camera/left/image" + suffix, "/camera/right/image" + suffix]
    results = [None] * a.viewers

    def viewer(k):
        s = Session(a.url)
        s.handshake()
        s.subscribe(topics)
        s.pump(lambda: False, time.monotonic() + a.seconds)
        msgs = s.messages()
        results[k] = {"messages": len(msgs), "bytes": sum(len(m[2]) for m in msgs)}
        s.ws.close()

    threads = [threading.Thread(target=viewer, args=(k,)) for k in range(a.viewers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    print(json.dumps({"viewers": a.viewers, "seconds": a.seconds, "jpeg": a.jpeg,
                      "per_viewer": results}))


def cmd_hostile(a):
    done = []
    # Garbage text and binary, unknown ops, a subscribe to a channel that does not exist. The
    # server may hang up on a client that breaks the protocol: then the next junk goes on a
    # new connection.
    junk = [("t", "not json"), ("t", "{"), ("t", "[]"), ("t", "{\"op\": 42}"),
            ("t", json.dumps({"op": "noSuchOp"})),
            ("t", json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 999999}]})),
            ("t", json.dumps({"op": "subscribe"})),
            ("t", json.dumps({"op": "setParameters", "parameters": "x"})),
            ("t", json.dumps({"op": "unsubscribe", "subscriptionIds": [12345]})),
            ("b", b""), ("b", b"\x00"), ("b", b"\xff" * 17), ("b", b"\x02\x01"),
            ("b", b"\x01" + b"\x00" * 20)] + [("t", "garbage " * 8)] * 2000
    s = Session(a.url)
    s.handshake()
    hangups = 0
    for kind, data in junk:
        for attempt in range(2):
            try:
                if kind == "t":
                    s.ws.send(data)
                else:
                    s.ws.send_binary(data)
                break
            except (websocket.WebSocketException, OSError):
                hangups += 1
                s = Session(a.url)
                s.handshake()
    try:
        s.pump(lambda: False, time.monotonic() + 0.5)
        s.ws.close()
    except (websocket.WebSocketException, OSError):
        pass
    done.append(f"garbage ({hangups} hang-ups)")
    # A 64 MB message.
    try:
        big = connect(a.url)
        big.send_binary(b"\x01" * (64 << 20))
        big.settimeout(5)
        try:
            big.recv()
        except Exception:
            pass
        big.close()
        done.append("64MB sent")
    except Exception as e:  # the server may cut the connection mid-send: that is fine
        done.append(f"64MB: connection ended ({type(e).__name__})")
    # 200 connections opened and dropped.
    for i in range(200):
        try:
            c = websocket.create_connection(a.url, subprotocols=[SUBPROTOCOL], timeout=5)
            if i % 2:
                c.close()
            else:
                c.sock.close()  # dropped without a close frame
        except Exception as e:
            fail(f"connection {i} refused: {e}")
    done.append("200 connections")
    # Still serving: a fresh client gets serverInfo and the channels.
    s = Session(a.url)
    s.handshake()
    print(json.dumps({"done": done, "hangups": hangups, "advertised_after": len(s.channels)}))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("watch")
    w.add_argument("--url", required=True)
    w.add_argument("--expect", required=True)
    w.add_argument("--seconds", type=float, default=3.0)
    w.add_argument("--image", default="/camera/left/image")
    w.add_argument("--annotations", default="/camera/left/annotations")
    st = sub.add_parser("set")
    st.add_argument("--url", required=True)
    st.add_argument("--timeout", type=float, default=5.0)
    st.add_argument("assign", nargs="+")
    c = sub.add_parser("call")
    c.add_argument("--url", required=True)
    c.add_argument("--service", required=True)
    c.add_argument("--timeout", type=float, default=5.0)
    c.add_argument("--on-stdin", action="store_true",
                   help="connect, print 'ready', call when a line arrives on stdin")
    sl = sub.add_parser("stall")
    sl.add_argument("--url", required=True)
    sl.add_argument("--seconds", type=float, default=10.0)
    ld = sub.add_parser("load")
    ld.add_argument("--url", required=True)
    ld.add_argument("--viewers", type=int, default=1)
    ld.add_argument("--seconds", type=float, default=10.0)
    ld.add_argument("--jpeg", action="store_true")
    h = sub.add_parser("hostile")
    h.add_argument("--url", required=True)
    a = p.parse_args()
    {"watch": cmd_watch, "set": cmd_set, "call": cmd_call, "stall": cmd_stall,
     "load": cmd_load, "hostile": cmd_hostile}[a.cmd](a)


if __name__ == "__main__":
    main()
