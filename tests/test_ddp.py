"""Data-parallel training: 2 CPU processes on gloo (< 60 s).

Both tests launch real processes through torchrun (MASTER_ADDR=127.0.0.1, a
free MASTER_PORT): one runs a worker script, so each rank can dump its final
parameters, one runs the ``genhoi train`` CLI. torchrun's agent hosts the
rendezvous store, as in a user's run; with ranks started by hand rank 0 hosts
it, and a rank 0 that exits first once made its peer abort in gloo's teardown.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import torch
from safetensors.torch import load_file

REPO = Path(__file__).resolve().parents[1]
TIMEOUT_S = 120

WORKER = textwrap.dedent("""
    import os
    import sys
    import torch
    torch.set_num_threads(1)
    from safetensors.torch import save_file
    from genhoi_core.models import contactdm as cdm
    from genhoi_core.nn.pointnet2 import MSGLayerSpec, PointNet2Config
    cdm.POINTNET_CONFIGS["tiny"] = PointNet2Config(
        sa_layers=(MSGLayerSpec(num_centroids=16, radii=(0.3,), num_samples=(8,), mlps=((16,),)),),
        global_mlp=(32,), name="tiny_test")
    from genhoi_core.training import train_contactdm
    data, out, dump_dir = sys.argv[1:4]
    config = cdm.ContactDMConfig(d_model=32, num_layers=1, num_heads=2, pointnet="tiny", contact_feature_dim=32)
    result = train_contactdm(data, out, config=config, steps=4, batch_size=1, seed=0, progress=False,
                             log_every=2, ema_start_step=1, ema_update_every=1)
    assert result.ranks_in_sync, "ranks drifted apart"
    save_file({k: v.contiguous() for k, v in result.model.state_dict().items()},
              os.path.join(dump_dir, f"rank{os.environ['RANK']}.st"))
""")


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _env(port: int) -> dict[str, str]:
    return {**os.environ, "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port), "OMP_NUM_THREADS": "1",
            "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}


def _torchrun(port: int) -> list[str]:
    return [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "--master_addr=127.0.0.1",
            f"--master_port={port}"]


def _wait(procs, what):
    outputs = []
    try:
        for proc in procs:
            out, _ = proc.communicate(timeout=TIMEOUT_S)
            outputs.append(out)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    for proc, out in zip(procs, outputs):
        assert proc.returncode == 0, f"{what} failed (rc {proc.returncode}):\n{out[-4000:]}"
    return outputs


def test_two_gloo_ranks_stay_identical(data_dir, tmp_path):
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    out, port = tmp_path / "ckpt", _free_port()
    cmd = _torchrun(port) + [str(script), str(data_dir), str(out), str(tmp_path)]
    _wait([subprocess.Popen(cmd, env=_env(port), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)], "DDP worker")
    rank0, rank1 = load_file(str(tmp_path / "rank0.st")), load_file(str(tmp_path / "rank1.st"))
    assert rank0.keys() == rank1.keys()
    assert all(torch.equal(rank0[k], rank1[k]) for k in rank0), "DDP ranks ended with different parameters"
    # rank 0 wrote the checkpoint (and its weights are the ranks' weights)
    from genhoi_core.training.checkpoint import _split

    saved, _, _ = _split(load_file(str(out / "model.safetensors")))
    assert all(torch.equal(saved[k], rank0[k]) for k in rank0)
    trainer = json.loads((out / "trainer.json").read_text())
    assert trainer["step"] == 4 and trainer["world_size"] == 2
    meta = json.loads((out / "config.json").read_text())
    assert meta["ddp"] == {"world_size": 2, "ranks_in_sync": True}
    assert [json.loads(line)["step"] for line in (out / "log.jsonl").read_text().splitlines()] == [2, 4]


def test_torchrun_cli(data_dir, tmp_path):
    from genhoi_core.models.contactdm import ContactDMConfig

    config = tmp_path / "tiny_prior.json"
    config.write_text(ContactDMConfig.without_contact_awareness(d_model=32, num_layers=1, num_heads=2).to_json())
    out, port = tmp_path / "prior", _free_port()
    cmd = _torchrun(port) + ["-m", "genhoi_core.cli", "train", "prior", "--data", str(data_dir), "--config",
                             str(config), "--out", str(out), "--steps", "3", "--batch-size", "1", "--no-progress"]
    (output,) = _wait([subprocess.Popen(cmd, env=_env(port), cwd=tmp_path, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True)], "torchrun")
    assert output.count("genhoi train prior: done at step 3/3") == 1, output[-4000:]  # rank 0 only
    meta = json.loads((out / "config.json").read_text())
    assert meta["kind"] == "prior" and meta["ddp"] == {"world_size": 2, "ranks_in_sync": True}
    assert json.loads((out / "trainer.json").read_text())["step"] == 3
