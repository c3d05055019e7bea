from pathlib import Path

import torch

from vqbet_cli.timing.host import cpu_model, host_description


def test_cpu_model_reads_the_model_name_line(tmp_path: Path) -> None:
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC 7B13\n")
    assert cpu_model(cpuinfo) == "AMD EPYC 7B13"


def test_cpu_model_falls_back_when_there_is_no_cpuinfo(tmp_path: Path) -> None:
    name = cpu_model(tmp_path / "missing")
    assert isinstance(name, str) and name


def test_host_description_on_the_cpu_names_no_gpu() -> None:
    host = host_description(torch.device("cpu"))
    assert set(host) == {"cpu", "cpu_capability", "cores", "tasks_running_elsewhere", "torch"}
    assert host["cores"] >= 1
