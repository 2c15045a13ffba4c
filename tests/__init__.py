"""kitti-prep test suite: a package, so that helpers are imported relatively (``from .fake_kitti import ...``)."""
