"""How two participants of one process discover each other's endpoints.

Two rclpy contexts (two Fast DDS participants) in this process; the first
creates N publishers, the second N matching subscriptions.  Prints how long after
the first create the publishers had all matched and how many UDP datagrams this machine received
meanwhile (``/proc/net/snmp`` ``Udp: InDatagrams``, machine-wide: run it on an
otherwise quiet machine).  With the shipped profile's
``intraprocess_delivery`` USER_DATA_ONLY the endpoint discovery travels through
the loopback transport; ``--profile`` with a copy set to FULL (Fast DDS's
default) delivers it in-process (docs/dds-delivery.md, Loose ends).
Figures only, nothing asserted; one SUMMARY line.

    ROS_DOMAIN_ID=161 ./env.sh python bench/intraprocess_discovery.py [--profile FILE] [-n 20]
"""

import argparse
import os
import sys
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from std_msgs.msg import Float64

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _graph import domain_env, udp_counter  # noqa: E402

ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
ap.add_argument('--profile', help='Fast DDS profile file (default: the shipped one)')
ap.add_argument('-n', type=int, default=20, help='publishers and subscriptions (default 20)')
args = ap.parse_args()
if args.profile:  # read when the first participant is created; rmw adds no transports
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = os.path.abspath(args.profile)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT'
domain_env()  # a private domain unless ROS_DOMAIN_ID is set; the shipped profile by default

contexts = [Context(), Context()]
for c in contexts:
    rclpy.init(context=c)
a = rclpy.create_node('discovery_probe_a', context=contexts[0])
b = rclpy.create_node('discovery_probe_b', context=contexts[1])
time.sleep(2.0)  # the participants have found each other
before, t0 = udp_counter('InDatagrams'), time.monotonic()
pubs = [a.create_publisher(Float64, f'probe_{i}', 10) for i in range(args.n)]
subs = [b.create_subscription(Float64, f'probe_{i}', lambda m: None, 10) for i in range(args.n)]
while time.monotonic() - t0 < 10.0 and sum(p.get_subscription_count() for p in pubs) < args.n:
    time.sleep(0.001)
took = time.monotonic() - t0
time.sleep(1.0)  # the acknowledgements that follow
matched = sum(p.get_subscription_count() for p in pubs)
print(
    f'SUMMARY intraprocess_discovery: {matched}/{args.n} matched {took * 1e3:.1f} ms after the first create, '
    f'{udp_counter("InDatagrams") - before} UDP datagrams received '
    f'(profile {os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE")})'
)
for node in (a, b):
    node.destroy_node()
for c in contexts:
    rclpy.shutdown(context=c)
