#!/usr/bin/env python3
"""Reference embeddings for the Rust MiniLM encoder's test (common/src/text/minilm_reference.json).

Independent of the Rust code: Hugging Face's `tokenizers` (the model's own tokenizer.json) and a
NumPy forward pass written from Hugging Face's BertModel (post-LN encoder, exact erf GELU),
followed by sentence-transformers' pipeline as the model's modules.json configures it: mean
pooling over the attention mask, then L2 normalisation. PyTorch would be the canonical
reference, but its PyPI wheel is several GB here; this is what the test checks against.

    pip install numpy tokenizers safetensors
    python3 tools/minilm_reference.py MODEL_DIR > common/src/text/minilm_reference.json
"""
import json
import math
import sys

import numpy as np
from safetensors.numpy import load_file
from tokenizers import Tokenizer

TEXTS = ["ship", "large vehicle", "truck w/box", "helicopter", "hot air balloon", "a large cargo ship"]


def layer_norm(x, w, b, eps=1e-12):
    mu = x.mean(-1, keepdims=True)
    var = ((x - mu) ** 2).mean(-1, keepdims=True)
    return (x - mu) / np.sqrt(var + eps) * w + b


def gelu(x):
    erf = np.vectorize(math.erf)
    return 0.5 * x * (1.0 + erf(x / math.sqrt(2.0)))


def embed(text, w, tok, cfg):
    enc = tok.encode(text)
    ids = np.array(enc.ids)
    n, h = len(ids), cfg["hidden_size"]
    heads = cfg["num_attention_heads"]
    p = lambda k: w[k].astype(np.float64)
    x = p("embeddings.word_embeddings.weight")[ids]
    x = x + p("embeddings.position_embeddings.weight")[:n] + p("embeddings.token_type_embeddings.weight")[0]
    x = layer_norm(x, p("embeddings.LayerNorm.weight"), p("embeddings.LayerNorm.bias"))
    for i in range(cfg["num_hidden_layers"]):
        pre = f"encoder.layer.{i}."
        lin = lambda v, name: v @ p(pre + name + ".weight").T + p(pre + name + ".bias")
        q, k, v = (lin(x, f"attention.self.{m}").reshape(n, heads, -1).transpose(1, 0, 2) for m in ("query", "key", "value"))
        scores = q @ k.transpose(0, 2, 1) / math.sqrt(h // heads)
        scores = np.exp(scores - scores.max(-1, keepdims=True))
        ctx = (scores / scores.sum(-1, keepdims=True)) @ v
        ctx = ctx.transpose(1, 0, 2).reshape(n, h)
        x = layer_norm(x + lin(ctx, "attention.output.dense"), p(pre + "attention.output.LayerNorm.weight"), p(pre + "attention.output.LayerNorm.bias"))
        ff = lin(gelu(lin(x, "intermediate.dense")), "output.dense")
        x = layer_norm(x + ff, p(pre + "output.LayerNorm.weight"), p(pre + "output.LayerNorm.bias"))
    pooled = x.mean(0)
    return (pooled / np.linalg.norm(pooled)).tolist()


def main():
    model = sys.argv[1]
    cfg = json.load(open(f"{model}/config.json"))
    tok = Tokenizer.from_file(f"{model}/tokenizer.json")
    tok.no_padding()  # one sentence at a time: no [PAD] to mask
    w = load_file(f"{model}/model.safetensors")
    w = {k.removeprefix("bert."): v for k, v in w.items()}
    out = {t: [round(v, 7) for v in embed(t, w, tok, cfg)] for t in TEXTS}
    json.dump({"source": "tools/minilm_reference.py (tokenizers + NumPy BertModel, mean pooling, L2)", "embeddings": out}, sys.stdout)
    print()


if __name__ == "__main__":
    main()
