# Every process's stats of a run, from any machine, with Zenoh's Python package
# (`pip install eclipse-zenoh==1.10.2`): python3 deploy/stats.py tcp/ROUTER:7447 RUN
import json, sys, zenoh
conf = zenoh.Config(); conf.insert_json5("mode", '"client"'); conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
with zenoh.open(conf) as session:
    for reply in session.get(f"diffvas/{sys.argv[2]}/stats/**"): print(reply.ok.payload.to_string())
