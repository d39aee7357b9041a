"""The cell processes wrapping the control core: controller node, diagnostics, process helpers."""
