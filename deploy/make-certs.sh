#!/usr/bin/env bash
# A test certificate authority and one certificate per diffvas identity, for the mTLS + access
# control configs in deploy/zenoh/secure/. For a trial or a closed cluster; a real deployment
# signs with its own CA (the identities only need these common names).
#
#   deploy/make-certs.sh OUT [ROUTER_HOST…]
#
# OUT/ca.pem, OUT/ca-key.pem   the CA (keep ca-key.pem off the cluster machines)
# OUT/<identity>/{ca.pem,cert.pem,key.pem}
#     for identity in router learner diffusion-worker actor evaluator monitor: copy the one a
#     machine runs as to its working directory as `certs/` (/opt/diffvas/certs for the systemd
#     units). The common name is the identity: the access-control policy grants by it.
# ROUTER_HOST: the names or IP addresses clients dial to reach the router (the router's and the
#     learner's certificates carry them, since the learner can host the router); localhost and
#     127.0.0.1 are always included.
set -euo pipefail

if [[ $# -lt 1 || $1 == -* ]]; then
    sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
fi
out=$1
shift
command -v openssl >/dev/null || { echo "make-certs: openssl not found" >&2; exit 1; }
mkdir -p "$out"
umask 077

san="DNS:localhost,IP:127.0.0.1"
for host in "$@"; do
    if [[ $host =~ ^[0-9.]+$ || $host == *:* ]]; then san+=",IP:$host"; else san+=",DNS:$host"; fi
done

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

if [[ ! -f $out/ca.pem ]]; then
    key "$out/ca-key.pem"
    openssl req -x509 -new -key "$out/ca-key.pem" -sha256 -days 825 -subj "/CN=diffvas test CA" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -out "$out/ca.pem"
fi

for identity in router learner diffusion-worker actor evaluator monitor; do
    dir=$out/$identity
    mkdir -p "$dir"
    key "$dir/key.pem"
    openssl req -new -key "$dir/key.pem" -subj "/CN=$identity" -out "$dir/cert.csr"
    # Every identity both dials and (router, learner) may listen: one certificate for both uses.
    openssl x509 -req -in "$dir/cert.csr" -CA "$out/ca.pem" -CAkey "$out/ca-key.pem" -CAcreateserial \
        -sha256 -days 825 -out "$dir/cert.pem" 2>/dev/null -extfile <(printf '%s\n' \
            "basicConstraints=critical,CA:FALSE" \
            "keyUsage=critical,digitalSignature" \
            "extendedKeyUsage=serverAuth,clientAuth" \
            "subjectAltName=$san")
    rm "$dir/cert.csr"
    cp "$out/ca.pem" "$dir/ca.pem"
done
rm -f "$out/ca.srl"
echo "make-certs: CA and identities (router learner diffusion-worker actor evaluator monitor) in $out; router names: $san"
