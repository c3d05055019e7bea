# The last steps every zoo/*/make.sh shares (and the test that builds a tiny model the same
# way, tests/test_zoo_make.py): `source zoo/lib.sh`, then call these from the repository root.

# latest_eval FOLDER ENV SEED EPISODES: the metrics.json of the newest `vqbet eval --env ENV
# --seed SEED --episodes EPISODES` under FOLDER (a run's eval/, or eval/zoo-NAME for a
# zoo:NAME). A checkpoint's evaluations (ENV-stepN-...) are not these.
latest_eval() {
  local found
  found=$(ls -d "$1/$2-seed$3-n$4-"* 2>/dev/null | tail -1)
  if [[ -z $found ]]; then
    echo "latest_eval: no evaluation of $2, seed $3, $4 episodes under $1" >&2
    return 1
  fi
  echo "$found/metrics.json"
}

# zoo_card RUN OUT [VQBET ZOO ADD OPTIONS...]: write the card of the zoo folder OUT with
# `vqbet zoo add RUN --out OUT --force`, its commands the array COMMANDS and its evaluations
# the array EVALS (metrics.json files, the first the card's headline), then copy each
# evaluation into OUT/eval/ as seedSEED-nEPISODES.json. Run it after the evaluations.
zoo_card() {
  local run=$1 out=$2 item name
  shift 2
  local flags=()
  for item in "${COMMANDS[@]}"; do flags+=(--command "$item"); done
  for item in "${EVALS[@]}"; do flags+=(--eval "$item"); done
  vqbet zoo add "$run" --out "$out" --force "$@" "${flags[@]}"
  mkdir -p "$out/eval"
  for item in "${EVALS[@]}"; do
    name=$(basename "$(dirname "$item")")
    if [[ ! $name =~ (seed[0-9]+-n[0-9]+)-[0-9]{8}-[0-9]{6}$ ]]; then
      echo "zoo_card: $item is not in a folder written by vqbet eval" >&2
      return 1
    fi
    cp "$item" "$out/eval/${BASH_REMATCH[1]}.json"
  done
}
