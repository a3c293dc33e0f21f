"""The LoRA path end to end on a tiny randomly initialised Llama (no download): SFT with training.lora, save,
load base + adapter in the hf-lora backend, constrained decoding to the JSON form."""

from __future__ import annotations

import pathlib

import pytest

pytest.importorskip("transformers")
pytest.importorskip("peft")
import regex  # noqa: E402
import torch  # noqa: E402

from bench.llm_data.templates import xdl_pairs  # noqa: E402
from schemas.llm import InventoryItem, Stir  # noqa: E402
from services.llm.backend import BackendUnavailable  # noqa: E402
from services.llm.generator import BackendSettings, Generator, GeneratorConfig  # noqa: E402
from services.llm.hf_backend import HFLoraBackend, form_regex, lora_prompt  # noqa: E402
from services.llm.jsonform import decode_steps, encode_steps  # noqa: E402
from training.lora import PRESETS, LoraSftConfig, examples, train  # noqa: E402

INV = (InventoryItem(id="beaker_A", kind="beaker", volume_ml=20.0), InventoryItem(id="flask_B", kind="flask"))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """A 2-layer Llama with a byte-level BPE trained here on the training split's text, saved to a folder."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import LlamaConfig, LlamaForCausalLM, PreTrainedTokenizerFast

    torch.manual_seed(0)
    corpus = [p.text + "\n" + encode_steps(p.steps) for p in xdl_pairs(0, 300, "train")]
    bpe = Tokenizer(models.BPE(unk_token=None))
    bpe.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    bpe.decoder = decoders.ByteLevel()
    bpe.train_from_iterator(corpus, trainers.BpeTrainer(vocab_size=400, special_tokens=["<eos>"],
                                                        initial_alphabet=pre_tokenizers.ByteLevel.alphabet()))
    tok = PreTrainedTokenizerFast(tokenizer_object=bpe, eos_token="<eos>", pad_token="<eos>")
    cfg = LlamaConfig(vocab_size=len(tok), hidden_size=64, intermediate_size=128, num_hidden_layers=2,
                      num_attention_heads=4, num_key_value_heads=2, max_position_embeddings=512, initializer_range=0.3,
                      eos_token_id=tok.eos_token_id, pad_token_id=tok.eos_token_id, bos_token_id=tok.eos_token_id)
    d = tmp_path_factory.mktemp("tiny-llama")
    LlamaForCausalLM(cfg).save_pretrained(d)
    tok.save_pretrained(d)
    return d


def test_examples_mask_the_prompt(tiny: pathlib.Path) -> None:
    from transformers import AutoTokenizer

    tok = AutoTokenizer.from_pretrained(tiny)
    pair = xdl_pairs(0, 1, "train")[0]
    ((ids, labels),) = examples(tok, [pair])
    n_prompt = len(tok(lora_prompt(tok, pair.text, pair.inventory), add_special_tokens=False).input_ids)
    assert labels[:n_prompt] == [-100] * n_prompt and labels[n_prompt:] == ids[n_prompt:]
    assert tok.decode(ids[n_prompt:-1]) == encode_steps(pair.steps) and ids[-1] == tok.eos_token_id


def test_form_regex_accepts_every_training_answer_and_rejects_absent_ids() -> None:
    for p in xdl_pairs(3, 200, "train"):
        assert regex.fullmatch(form_regex(p.inventory), encode_steps(p.steps)), encode_steps(p.steps)
        assert decode_steps(encode_steps(p.steps)) == list(p.steps)
    rx = form_regex(INV)
    assert regex.fullmatch(rx, '{"steps":[{"op":"Stir","vessel":"tube_C","time_s":2,"stir_speed_rpm":250}]}') is None
    assert regex.fullmatch(rx, '{"steps":[{"op":"Stir","vessel":"beaker', partial=True) is not None


def test_sft_lowers_the_loss_and_the_adapter_decodes_constrained(tiny: pathlib.Path, tmp_path: pathlib.Path) -> None:
    torch.set_num_threads(1)
    pairs = xdl_pairs(0, 16, "train")
    cfg = LoraSftConfig(base=str(tiny), rank=8, alpha=16, lr=3e-2, batch_size=8, micro_batch=4, epochs=12,
                        target_modules=("q_proj", "v_proj", "o_proj", "down_proj"))
    stats = train(cfg, str(tmp_path / "adapter"), pairs=pairs, log=lambda *_: None)
    assert stats["steps"] == 24 and stats["examples_seen"] == 192
    assert stats["last_loss"] < 0.5 * stats["first_loss"], stats
    assert (tmp_path / "adapter" / "adapter_config.json").is_file()
    size = (tmp_path / "adapter" / "adapter_model.safetensors").stat().st_size
    assert 0 < size < 200_000  # rank-8 q/v adapters of a 64-wide, 2-layer model: a few kB of weights
    backend = HFLoraBackend.load(str(tiny), str(tmp_path / "adapter"))
    for p in pairs[:3]:
        steps = backend.generate(p.text, p.inventory)  # whatever a weak model says, the grammar holds
        assert regex.fullmatch(form_regex(p.inventory), backend.last_answer)
        ids = {it.id for it in p.inventory}
        assert all(getattr(s, a) in ids for s in steps for a in ("vessel", "from_vessel", "to_vessel", "object")
                   if hasattr(s, a))


def test_backend_degrades_with_named_errors(tiny: pathlib.Path, tmp_path: pathlib.Path) -> None:
    with pytest.raises(BackendUnavailable, match="needs a model: set AUTOCHEM_LLM_HF_MODEL"):
        Generator(GeneratorConfig(backend="hf-lora"))
    with pytest.raises(BackendUnavailable, match="is not a local folder or .gguf file"):
        HFLoraBackend.load(str(tmp_path / "nowhere"), None)
    with pytest.raises(BackendUnavailable, match="holds no LoRA adapter"):
        HFLoraBackend.load(str(tiny), str(tmp_path))
    gen = Generator(GeneratorConfig(backend="hf-lora", settings=BackendSettings(hf_model=str(tiny))))
    rep = gen.generate("stir beaker_A for 2 s", INV)
    assert rep.backend == "hf-lora" and (rep.protocol is not None or rep.error is not None)
    assert rep.protocol is None or all(s.vessel in ("beaker_A", "flask_B") for s in rep.protocol.steps
                                       if isinstance(s, Stir))


def test_paper_preset() -> None:
    p = PRESETS["llama-3.2-1b"]
    assert (p.rank, p.alpha, p.dropout, p.lr, p.batch_size, p.epochs, p.n_train) == (16, 32, 0.05, 2e-4, 16, 5, 5000)
    assert p.quantize_4bit and p.optim == "adamw_8bit"
    with pytest.raises(ValueError, match="not a multiple"):
        LoraSftConfig(base="x", batch_size=10, micro_batch=4)


def test_the_dev_mix_trains_on_seeds_the_benchmark_never_draws() -> None:
    from bench.llm_data.indirect import indirect_pairs
    from bench.llm_data.structures import structures_pairs
    from training.lora import training_pairs

    mix = training_pairs(0, 60, "dev")
    assert len(mix) == 60 and mix == training_pairs(0, 60, "dev")
    assert sum(p.split == "train" for p in mix) == 30  # half the train split, half the six dev generators
    bench_texts = {p.text for s in range(6) for fn in (indirect_pairs, structures_pairs) for p in fn(s, 100)}
    assert not bench_texts & {p.text for p in mix}
    assert training_pairs(0, 10) == xdl_pairs(0, 10, "train")
    with pytest.raises(ValueError, match="unknown mix 'blind'"):
        training_pairs(0, 10, "blind")


def test_the_shipped_preset_is_the_recorded_run() -> None:
    import json

    from services.llm.hf_backend import ADAPTERS

    recorded = json.loads((ADAPTERS / "smollm2" / "train_stats.json").read_text())["config"]
    preset = PRESETS["smollm2-135m"]
    for k in ("rank", "alpha", "dropout", "lr", "batch_size", "micro_batch", "epochs", "n_train", "seed", "mix"):
        assert recorded[k] == getattr(preset, k), k
    assert tuple(recorded["target_modules"]) == preset.target_modules
