"""The README's Python examples run as written (the certificate one on a freshly made file)."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_python_block_runs(index, tmp_path, monkeypatch):
    code = BLOCKS[index]
    if "from_certificate" in code:
        from nmpc_gap import CalibrationCertificate, PercentileMPC
        from nmpc_gap.mpc.certificate import config_hash

        cfg = PercentileMPC().configuration()
        out = tmp_path / "nmpc-gap-calibration"
        out.mkdir()
        CalibrationCertificate(
            bound=0.05, epsilon=0.01, confidence=1 - 0.99**459, n_environments=459,
            n_samples=300,
            config_hash=config_hash(cfg), config=cfg,
        ).to_json(out / "certificate_np300.json")
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"README block {index}", "exec"), {"__name__": "__readme__"})


def test_readme_has_the_two_commands():
    text = README.read_text()
    assert "pip install . && nmpc-gap calibrate" in text
    assert '<!-- test-command -->\n```bash\n' in text and "pytest" in text
