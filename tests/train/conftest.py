import pytest

from flymimic.train.config import load_config

TINY = [
    "model.name=cfc",
    "model.hparams={units: 8, backbone_units: 8, backbone_layers: 1, backbone_dropout: 0.2}",
    "data.options={episodes: 12, min_length: 20, max_length: 40}",
    "data.window=16",
    "data.shift=8",
    "data.batch_size=8",
    "data.validation_split=0.2",
    "train.epochs=2",
    "train.lr=0.01",
    "train.progress=false",
    "train.threads=1",
]


@pytest.fixture
def tiny_config():
    """A RunConfig that trains in well under a second per epoch, plus extra overrides."""

    def make(*overrides: str):
        return load_config(None, [*TINY, *overrides])

    return make
