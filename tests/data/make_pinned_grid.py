"""Pins a small grid's per-seed numbers from the code before the issue-15 refactor."""
import hashlib, json, sys, time
import immorl_jax
from immorl_jax.experiments import jobs
from immorl_jax.experiments import config as C

SMALL = dict(
    n_episodes=200, episodes_per_proposal=25, warmup_proposals=2, predictor_fit_steps=20,
    predictor_steps_per_sample=2, explorer_updates_per_proposal=2, explorer_batch_size=4,
    episodes_per_weight=50, tlo_preferences=4, test_preferences=3, test_episodes_per_preference=100,
    eval_episodes=2,
)
envs = sys.argv[1].split(",")
out = {}
for env in envs:
    js = [jobs.Job(env, C.preset("default", method=m, condition=c, **SMALL), seeds=3, key=0)
          for m in ("ols", "tlo", "im-morl", "rm-morl") for c in ("stationary", "non-stationary")]
    t = time.time()
    for j, r in zip(js, jobs.run(js, devices=1)):
        digest = {part: {f: hashlib.sha256(json.dumps(v).encode()).hexdigest()[:16] for f, v in r["records"][part].items()}
                  for part in ("train", "test")}
        out[f"{env} {r['method']} {r['condition']}"] = {
            "metrics": r["metrics"], "per_preference_median": r["per_preference_median"],
            "test_vector_return": r["records"]["test"]["vector_return"], "records_sha256": digest}
    print(env, time.time() - t, flush=True)
json.dump(out, open(sys.argv[2], "w"), indent=1)
