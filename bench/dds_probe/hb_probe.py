"""Count RTPS HEARTBEAT submessages on loopback for a domain: is the 100 ms heartbeat applied?
Usage: python hb_probe.py DOMAIN SECONDS  (root: AF_PACKET on lo)."""
import socket, struct, sys, time
dom, secs = int(sys.argv[1]), float(sys.argv[2])
lo, hi = 7400 + 250 * dom, 7400 + 250 * dom + 250
s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(0x0003))
s.bind(('lo', 0)); s.settimeout(0.2)
hb = data = 0; hb_user = 0; end = time.monotonic() + secs
while time.monotonic() < end:
    try:
        pkt, addr = s.recvfrom(65535)
    except socket.timeout:
        continue
    if addr[2] == socket.PACKET_OUTGOING:   # each loopback packet is seen twice
        continue
    if len(pkt) < 14 + 20 + 8 + 20 or pkt[12:14] != b'\x08\x00' or pkt[14 + 9] != 17:
        continue
    ihl = (pkt[14] & 0x0f) * 4
    u = 14 + ihl
    dport = struct.unpack('!H', pkt[u + 2:u + 4])[0]
    if not lo <= dport < hi:
        continue
    r = pkt[u + 8:]
    if r[:4] != b'RTPS':
        continue
    i = 20
    while i + 4 <= len(r):
        sid, flags = r[i], r[i + 1]
        ln = struct.unpack('<H' if flags & 1 else '>H', r[i + 2:i + 4])[0]
        if sid == 0x07:
            hb += 1
            if (dport - lo) >= 10 and (dport - lo) % 2 == 1:
                hb_user += 1
        elif sid == 0x15:
            data += 1
        if ln == 0:
            break
        i += 4 + ln
print(f'domain {dom}: {hb} HEARTBEAT ({hb_user} to user-data ports), {data} DATA submessages in {secs:g} s')
