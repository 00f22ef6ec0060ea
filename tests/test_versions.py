"""dynamics.versions against importlib.metadata (the second route)."""
from importlib import metadata

from dynamics.versions import PACKAGES, package_versions


def test_versions_from_dist_info_names_equal_importlib_metadata() -> None:
    got = package_versions()
    assert list(got) == list(PACKAGES)
    for p in PACKAGES:
        try:
            want = metadata.version(p)
        except metadata.PackageNotFoundError:
            want = None
        assert got[p] == want, p


def test_each_call_returns_a_new_dict() -> None:
    a = package_versions()
    a["numpy"] = "changed"
    assert package_versions()["numpy"] != "changed"
