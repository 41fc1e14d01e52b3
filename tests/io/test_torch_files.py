"""One reader for models, checkpoints and detector weights: bad files give one-line errors."""

from __future__ import annotations

import pytest
import torch

from semvol_cli.errors import ModelFileError, SemvolError
from semvol_cli.io.torch_files import read_torch_file


class _OtherError(SemvolError):
    pass


def test_a_file_of_an_accepted_kind_is_read(tmp_path):
    path = tmp_path / "m.pt"
    torch.save({"kind": "b", "w": torch.ones(2)}, path)
    data = read_torch_file(path, kinds=("a", "b"), what="a model", fix="retrain")
    assert data["kind"] == "b" and torch.equal(data["w"], torch.ones(2))


def test_missing_truncated_foreign_and_mislabelled_files_are_named_with_the_fix(tmp_path):
    good = tmp_path / "good.pt"
    torch.save({"kind": "a", "w": torch.arange(1000.0)}, good)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[:300])
    text = tmp_path / "text.pt"
    text.write_text("hello")
    other = tmp_path / "other.pt"
    torch.save({"kind": "z"}, other)
    listed = tmp_path / "list.pt"
    torch.save([1, 2], listed)
    cases = ((tmp_path / "none.pt", "no such file"), (truncated, "unreadable"), (text, "unreadable"),
             (other, "its kind is 'z'"), (listed, "is not a model"))
    for path, message in cases:
        with pytest.raises(ModelFileError) as info:
            read_torch_file(path, kinds=("a",), what="a model", fix="retrain it")
        text_ = str(info.value)
        assert str(path) in text_ and message in text_ and text_.endswith("retrain it") and "\n" not in text_
    with pytest.raises(_OtherError):
        read_torch_file(text, kinds=("a",), what="a model", fix="retrain", error=_OtherError)
