import pytest
from tests.shared_files import COPY_DIR, shared_dir


@pytest.mark.parametrize("name", ["metric_vectors.json", "r2r_vlnce_example.json"])
def test_the_copy_in_tests_data_equals_the_shared_contract(name):
    folder = shared_dir()
    if folder is None:
        pytest.skip("no ../shared folder beside this checkout: the tests use the copy in tests/data")
    assert (COPY_DIR / name).read_bytes() == (folder / name).read_bytes()
