"""Write a shipped model's card (README.md) from its training run and its benchmark table.

    python bench/model_card.py --name geodexgrasp-shadow --run runs/geodexgrasp-shadow \
        --table runs/table/table.json --data datasets/shadow-v1 \
        --out src/equigrasp/pretrained_models/geodexgrasp-shadow/README.md

Everything in the card is read from files: the config and weights (parameters, size), each
stage's train_config.json and log.csv (steps, batch, learning rate, seconds per step, the kept
step and its validation loss), the dataset's index and splits, and the benchmark rows.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from equigrasp._io import atomic_write
from equigrasp.data.dataset import GraspDataset, load_splits
from equigrasp.methods.geodexgrasp import GeoDexGrasp
from equigrasp.methods.training import read_best, read_log

STAGES = ("rotation", "pose", "joint")


def stage_rows(train_dir: Path) -> list[str]:
    rows = ["| stage | steps | batch | lr (decay) | s / step | wall min | kept step | val loss there |",
            "|---|---|---|---|---|---|---|---|"]
    for stage in STAGES:
        folder = train_dir / stage
        if not (folder / "log.csv").is_file():
            continue
        settings = json.loads((folder / "train_config.json").read_text())
        log = read_log(folder / "log.csv")
        seconds = [v for _, v in log.get("seconds_per_step", [])]
        per_step = sum(seconds) / len(seconds) if seconds else float("nan")
        best = read_best(folder)
        decay = f"x{settings['lr_gamma']} every {settings['lr_step']}" if settings["lr_step"] else "constant"
        kept, value = (best["step"], f"{best['value']:.4g}") if best else (settings["steps"], "-")
        world = settings.get("world_size", 1)
        batch = f"{settings['batch_size']} x {world} processes" if world > 1 else settings["batch_size"]
        rows.append(f"| {stage} | {settings['steps']} | {batch} | {settings['lr']} ({decay}) | "
                    f"{per_step:.2f} | {per_step * settings['steps'] / 60:.0f} | {kept} | {value} |")
    return rows


def table_rows(table: dict) -> list[str]:
    columns = [("method", "method"), ("success_default", "success (default)"),
               ("success_dexgraspbench", "success (dexgraspbench)"), ("penetration_mean_mm", "penetration mm"),
               ("emd", "EMD"), ("grasps_per_s_256", "grasps/s (256)")]
    lines = ["| " + " | ".join(title for _, title in columns) + " |", "|" + "---|" * len(columns)]
    for row in table["rows"]:
        cells = []
        for key, _ in columns:
            value = row.get(key)
            if value is None:
                cells.append("-")
            elif isinstance(value, str):
                cells.append(value)
            elif key.startswith("success"):
                cells.append(f"{100 * value:.1f} %")
            else:
                cells.append(f"{value:.3g}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--name", required=True)
    parser.add_argument("--run", required=True, help="the folder bench/train_default_model.sh trained into")
    parser.add_argument("--table", default=None, help="table.json of bench/geodexgrasp_benchmark.py")
    parser.add_argument("--data", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--command", default="bash bench/train_default_model.sh")
    parser.add_argument("--benchmark-command", default=None)
    parser.add_argument("--data-commit", default=None, help="the git commit whose dataset the model was trained on")
    args = parser.parse_args()
    run = Path(args.run)
    model_dir = run / "train" / "model"
    model = GeoDexGrasp.from_pretrained(model_dir)
    parameters = sum(p.numel() for p in model.parameters())
    size_mb = (model_dir / "model.safetensors").stat().st_size / 1e6
    splits = load_splits(args.data)
    train = GraspDataset(args.data, "train", num_points=16)
    config = model.config.to_dict()
    lines = [f"# {args.name}", "",
             f"GeoDexGrasp for the {model.config.hand} hand, trained on `{args.data}`. Load it with "
             f"`equigrasp.load(\"{args.name}\")`; `equigrasp sample` uses it by default.", "",
             "## Data", "",
             f"* {len(train)} passed grasps of the {len(splits['train'])} training objects of `{args.data}` "
             f"({len(splits['val'])} validation objects select the weights, {len(splits['test'])} test objects "
             "are never seen; see its card in docs/datasets/).",
             "* The encoder was pre-trained on the object clouds of the built-in sets without the test objects.",
             *([f"* The dataset as of commit {args.data_commit}. Later top-ups add grasps to `{args.data}`, so the "
                "training script run on a later checkout trains on more data than this model saw; check out that "
                f"commit's `{args.data}` to reproduce it."] if args.data_commit else []), "",
             "## Model", "",
             f"* {parameters:,} parameters; `model.safetensors` {size_mb:.1f} MB.",
             f"* Stage 3 `{config['stage3']}`, {config['num_points']} cloud points, "
             f"{config['sampler']} with {config['sampler_steps']} steps by default.",
             "* The full config is `config.json` beside this file.", "",
             "## Training", "",
             f"`{args.command}` (resumable). Measured on the development machine (2 cores, 1 torch thread per process; the time of the validation checks is not included):", "",
             *stage_rows(run / "train"), ""]
    if args.table:
        table = json.loads(Path(args.table).read_text())
        lines += ["## Results", "",
                  f"On the {len(table['objects'])} test objects of `{table['data']}`, {table['n']} grasps per "
                  "object, judged by equigrasp's shake test (BENCHMARKS.md has every column and row):", "",
                  *table_rows(table), ""]
        if args.benchmark_command:
            lines += [f"Command: `{args.benchmark_command}`", ""]
    with atomic_write(Path(args.out), "w") as f:
        f.write("\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
