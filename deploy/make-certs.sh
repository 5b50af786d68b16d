#!/usr/bin/env bash
# A test certificate authority, one certificate per diffvas instance, and the router config whose
# access-control policy names them, for the mTLS configs in deploy/zenoh/secure/. For a trial or
# a closed cluster; a real deployment signs with its own CA (the instances need only these
# common names, and the policy below).
#
#   deploy/make-certs.sh OUT [--router-host HOST]… INSTANCE…
#
# INSTANCE: a process's id, which is also its certificate's common name and what it may send
#     on: actor-…, evaluator-…, diffusion-worker-…, learner-…, monitor…, router… (zenohd), e.g.
#     router learner-0 diffusion-worker-b0 actor-c{0..3} evaluator-0 monitor. An actor may put
#     trajectories only on its own key, a worker serve reconstructions and hold a worker's
#     liveliness token only under its own id, an evaluator put evaluations only on its own key.
# OUT/ca.pem, OUT/ca-key.pem   the CA (keep ca-key.pem off the cluster machines)
# OUT/<instance>/{ca.pem,cert.pem,key.pem}   copy to that process's working directory as certs/
# OUT/router.json5   deploy/zenoh/secure/router.json5 with the policy for these instances (and
#     those of earlier calls with the same OUT): the router's config, zenohd's or the learner's
# --router-host HOST: a name or IP address clients dial to reach the router (every certificate
#     carries them, since the learner can host the router); localhost and 127.0.0.1 always are.
set -euo pipefail

usage() { sed -n '2,19p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
[[ $# -ge 2 && $1 != -* ]] || usage
out=$1
shift
san="DNS:localhost,IP:127.0.0.1"
instances=()
while [[ $# -gt 0 ]]; do
    case $1 in
        --router-host)
            [[ $# -ge 2 ]] || usage
            if [[ $2 =~ ^[0-9.]+$ || $2 == *:* ]]; then san+=",IP:$2"; else san+=",DNS:$2"; fi
            shift 2 ;;
        -*) usage ;;
        *) instances+=("$1"); shift ;;
    esac
done
[[ ${#instances[@]} -gt 0 ]] || usage

policy=$(dirname "$0")/access-policy.sh
template=$(dirname "$0")/zenoh/secure/router.json5
# Refuses a bad id (naming it) before anything is made.
"$policy" "$template" "${instances[@]}" >/dev/null
command -v openssl >/dev/null || { echo "make-certs: openssl not found" >&2; exit 1; }
mkdir -p "$out"
umask 077

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

if [[ ! -f $out/ca.pem ]]; then
    key "$out/ca-key.pem"
    openssl req -x509 -new -key "$out/ca-key.pem" -sha256 -days 825 -subj "/CN=diffvas test CA" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -out "$out/ca.pem"
fi

for id in "${instances[@]}"; do
    dir=$out/$id
    mkdir -p "$dir"
    key "$dir/key.pem"
    openssl req -new -key "$dir/key.pem" -subj "/CN=$id" -out "$dir/cert.csr"
    # Every instance dials and (router, learner) may listen: one certificate for both uses.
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

# The policy covers every instance with a certificate in OUT, so calls can add instances.
known=()
for cert in "$out"/*/cert.pem; do known+=("$(basename "$(dirname "$cert")")"); done
"$policy" "$template" "${known[@]}" >"$out/router.json5"
echo "make-certs: CA and ${#instances[@]} instance(s) in $out (policy for ${#known[@]} in $out/router.json5); router names: $san"
