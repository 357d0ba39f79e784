"""High-level benchmark: VOMP fit and P(h | p) queries against straightforward references.

Default: VOMP (epsilon 0.001, L 4) fitted on 10,000 seeded words over +-1..+-5 from a
known order-2 source, then ``predict_proba`` for 100,000 partials (prefixes of held-out
words, some with a stray letter so they need the fallback), asked in batches of
10,000. References in the same run: a dict-counting fit that must grow the same tree,
and the authors' way of answering a query (scan every candidate for compatibility,
walk the tree for each compatible one, normalise), timed on a subset and extrapolated.

``--model autoregressive``: the autoregressive model's training time on 5,000 words, with the
order-2 n-gram as the reference for held-out log-loss.

Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections import defaultdict

import numpy as np

from topotorch.highlevel import VOMP, AutoregressiveSignatureModel, NGram
from topotorch.highlevel.synthetic import MarkovWordSource
from topotorch.highlevel.vomp import START
from topotorch.topology.words import alphabet, is_prefix

ALPHABET = alphabet(5)


def source() -> MarkovWordSource:
    return MarkovWordSource(ALPHABET, order=2, concentration=0.03, p_end=0.25, seed=0)


def make_queries(words, n, seed):
    """Prefixes of ``words``; one in 20 gets a stray last letter (often needs the fallback)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in rng.integers(0, len(words), n):
        w = words[i]
        p = w[: int(rng.integers(0, len(w) + 1))]
        if rng.random() < 0.05:
            a = ALPHABET[int(rng.integers(0, len(ALPHABET)))]
            if not (p and p[-1] == -a):
                p = (*p, a)
        out.append(p)
    return out


def reference_tree(words, A, eps, L):
    """Grown tree by plain dict counting and the documented P(s) * KL >= epsilon rule."""
    counts = defaultdict(lambda: np.zeros(len(A)))
    li = {a: i for i, a in enumerate(A)}
    n_pos = 0
    for w in words:
        hist = (START, *w)
        for t, a in enumerate(w):
            n_pos += 1
            for k in range(min(L, t + 1) + 1):
                counts[hist[t + 1 - k : t + 1] if k else ()][li[a]] += 1

    def dist(c):
        return (counts[c] + 1) / (counts[c].sum() + len(A))

    nodes = {()}
    for s in list(counts):
        if not s:
            continue
        p_s = counts[s].sum() / n_pos
        p, q = dist(s), dist(s[1:])
        if p_s >= eps and p_s * float((p * np.log(p / q)).sum()) >= eps:
            nodes.update(s[k:] for k in range(len(s)))
    return {c: counts[c] for c in nodes}


def reference_query(model, p, log_len_prior):
    """The authors' way: scan all candidates, walk the tree for each compatible one."""
    k = len(p)
    while True:
        comp = [i for i, h in enumerate(model.candidates_) if is_prefix(p[:k], h)]
        logw = {i: model.tree_.log_prob(model.candidates_[i]) + log_len_prior[i] for i in comp}
        logw = {i: v for i, v in logw.items() if v > -math.inf}
        if logw or k == 0:
            break
        k -= 1
    row = np.zeros(len(model.candidates_))
    m = max(logw.values())
    z = sum(math.exp(v - m) for v in logw.values())
    for i, v in logw.items():
        row[i] = math.exp(v - m) / z
    return row


def bench_vomp(n_queries: int, n_reference: int) -> dict:
    src = source()
    train, held_out = src.sample(10_000, seed=1), src.sample(2_000, seed=2)
    queries = make_queries(held_out, n_queries, seed=3)

    t0 = time.perf_counter()
    model = VOMP(epsilon=0.001, max_context=4).fit(train, alphabet=ALPHABET)
    fit_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    ref_nodes = reference_tree(train, ALPHABET, 0.001, 4)
    fit_ref_s = time.perf_counter() - t0
    same_tree = set(ref_nodes) == set(model.tree_.contexts) and all(
        np.array_equal(ref_nodes[c], model.tree_.counts[model.tree_.index[c]])
        for c in ref_nodes
    )

    batch = 10_000
    t0 = time.perf_counter()
    for lo in range(0, n_queries, batch):
        model.predict_proba(queries[lo : lo + batch])
    predict_s = time.perf_counter() - t0
    fallbacks = model.n_fallbacks_
    distinct = sorted(set(queries), key=lambda w: (len(w), w))
    model._reset_cache()  # every distinct partial computed from scratch once
    t0 = time.perf_counter()
    model.predict_proba(distinct)
    cold_s = time.perf_counter() - t0

    counts = model.length_counts_
    with np.errstate(divide="ignore"):
        log_len = [math.log(counts[len(h)] / counts.sum()) if counts[len(h)] else -math.inf
                   for h in model.candidates_]
    sub = queries[:n_reference]
    t0 = time.perf_counter()
    ref_rows = np.array([reference_query(model, p, log_len) for p in sub])
    ref_s = time.perf_counter() - t0
    diff = float(np.abs(model.predict_proba(sub) - ref_rows).max())
    ref_total = ref_s / len(sub) * n_queries
    return {
        "benchmark": "highlevel_vomp",
        "n_train_words": len(train),
        "alphabet_size": len(ALPHABET),
        "epsilon": 0.001,
        "max_context": 4,
        "n_candidates": len(model.candidates_),
        "n_tree_nodes": len(model.tree_.contexts),
        "n_automaton_states": len(model.automaton_.states),
        "fit_s": round(fit_s, 4),
        "fit_reference_s": round(fit_ref_s, 4),
        "same_tree_as_reference": bool(same_tree),
        "n_queries": n_queries,
        "n_distinct_queries": len(set(queries)),
        "fallback_rows": int(fallbacks),
        "predict_s": round(predict_s, 4),
        "predict_distinct_cold_s": round(cold_s, 4),
        "reference_queries": len(sub),
        "reference_extrapolated_s": round(ref_total, 3),
        "speedup": round(ref_total / predict_s, 1),
        "max_abs_diff": diff,
        "agree": bool(diff <= 1e-12 and same_tree),
        "targets_met": bool(fit_s <= 1 and predict_s <= 1 and ref_total / predict_s >= 20),
    }


def bench_ar() -> dict:
    src = source()
    train, test = src.sample(5_000, seed=1), src.sample(1_000, seed=2)
    t0 = time.perf_counter()
    model = AutoregressiveSignatureModel().fit(train, alphabet=ALPHABET)
    fit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = NGram(n=3).fit(train, alphabet=ALPHABET)
    ref_s = time.perf_counter() - t0
    return {
        "benchmark": "highlevel_autoregressive_fit",
        "n_train_words": len(train),
        "fit_s": round(fit_s, 2),
        "n_epochs": model.n_epochs_,
        "held_out_logloss": round(model.score(test), 4),
        "ngram3_fit_s": round(ref_s, 3),
        "ngram3_held_out_logloss": round(ref.score(test), 4),
        "source_entropy": round(float(-src.log_prob(test).mean()), 4),
        "target_met": bool(fit_s <= 60),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", choices=["vomp", "autoregressive"], default="vomp")
    parser.add_argument("--queries", type=int, default=100_000)
    parser.add_argument("--reference-queries", type=int, default=2_000)
    args = parser.parse_args()
    if args.model == "autoregressive":
        result = bench_ar()
    else:
        result = bench_vomp(args.queries, args.reference_queries)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
