#!/usr/bin/env bash
# The router config TEMPLATE (deploy/zenoh/secure/router.json5) with an access-control policy
# for these instances written between its `// access-policy:` lines, on standard output.
# make-certs.sh runs it for the instances it certified.
#
#   deploy/access-policy.sh TEMPLATE INSTANCE…
#
# An instance's id is its certificate's common name; its prefix says its role (actor-…,
# evaluator-…, diffusion-worker-…, learner-…, monitor…, router…). Each gets its role's rules
# (the template's) and one rule of its own: the keys that carry its id, and only those —
#   actor X              put on traj/X
#   evaluator X          put on eval/X
#   diffusion-worker X   serve recon/X
#   each of those and learners   hold alive/<role>/X, answer stats/<role>/X
set -euo pipefail

[[ $# -ge 2 ]] || { sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
template=$1
shift
[[ -f $template ]] || { echo "access-policy: $template not found" >&2; exit 1; }
grep -q '// access-policy: from here' "$template" && grep -q '// access-policy: to here' "$template" ||
    { echo "access-policy: $template has no '// access-policy: from here' … 'to here' lines" >&2; exit 1; }

role_of() {
    case $1 in
        actor-*) echo actor ;;
        evaluator-*) echo evaluator ;;
        diffusion-worker-*) echo diffusion-worker ;;
        learner-*) echo learner ;;
        monitor*) echo monitor ;;
        router*) echo router ;;
        *) return 1 ;;
    esac
}

# What an instance of each role may send on a key that carries its id.
own_messages() {
    case $1 in
        actor | evaluator) echo '"put", "liveliness_token", "declare_queryable", "reply"' ;;
        diffusion-worker) echo '"declare_queryable", "reply", "liveliness_token"' ;;
        learner) echo '"liveliness_token", "declare_queryable", "reply"' ;;
    esac
}
# Those keys; `diffvas/*/`: every run.
own_keys() {
    local role=$1 id=$2 data=
    case $role in
        actor) data="\"diffvas/*/traj/$id\", " ;;
        evaluator) data="\"diffvas/*/eval/$id\", " ;;
        diffusion-worker) data="\"diffvas/*/recon/$id\", " ;;
    esac
    echo "$data\"diffvas/*/alive/$role/$id\", \"diffvas/*/stats/$role/$id\""
}
# "a", "b", …
quoted() { printf '"%s", ' "$@" | sed 's/, $//'; }

rules='' subjects='' own=''
declare -A of_role=()
for id in "$@"; do
    if ! role=$(role_of "$id") || [[ ! $id =~ ^[A-Za-z0-9._-]+$ ]]; then
        echo "access-policy: '$id' is not an instance id (actor-…, evaluator-…, diffusion-worker-…, learner-…, monitor…, router…; letters, digits, . _ -)" >&2
        exit 2
    fi
    # The router is no client of itself: no subject.
    [[ $role == router ]] && continue
    of_role[$role]+="$id "
    subjects+="      { id: \"$id\", cert_common_names: [\"$id\"] },"$'\n'
    [[ $role == monitor ]] && continue
    rules+="      { id: \"own-$id\", permission: \"allow\", flows: [\"ingress\"],"$'\n'
    rules+="        messages: [$(own_messages "$role")],"$'\n'
    rules+="        key_exprs: [$(own_keys "$role" "$id")] },"$'\n'
    own+="      { rules: [\"own-$id\"], subjects: [\"$id\"] },"$'\n'
done

policies=''
# A policy: these rules for the instances of these roles (none: no policy).
grant() {
    local rules=$1 ids=()
    shift
    for role in "$@"; do
        # shellcheck disable=SC2206 # ids are checked above: no spaces or globs
        ids+=(${of_role[$role]:-})
    done
    [[ ${#ids[@]} -gt 0 ]] && policies+="      { rules: [$(quoted $rules)],"$'\n'"        subjects: [$(quoted "${ids[@]}")] },"$'\n'
    return 0
}
grant "deliver watch-presence" learner diffusion-worker actor evaluator monitor
grant "publish-weights collect-results" learner
grant "follow-weights ask-reconstructions" actor evaluator
grant "watch" monitor

generated="$rules    ],
    subjects: [
$subjects    ],
    policies: [
$policies$own    ],"
GENERATED=$generated awk '
    /\/\/ access-policy: from here/ { print; print ENVIRON["GENERATED"]; skip = 1; next }
    /\/\/ access-policy: to here/ { skip = 0 }
    !skip { print }
' "$template"
