"""Device selection with a clear error where CUDA is asked for but absent."""
import torch

from ptt_ros.errors import UserError


def resolve_device(name: str = 'auto') -> torch.device:
    """'auto' (CUDA when available, else CPU), 'cpu', 'cuda' or 'cuda:N' -> torch.device."""
    name = str(name).strip().lower()
    if name == 'auto':
        return torch.device('cuda' if torch.cuda.is_available() else 'cpu')
    if name == 'cpu':
        return torch.device('cpu')
    if name == 'cuda' or name.startswith('cuda:'):
        if not torch.cuda.is_available():
            raise UserError(f"device '{name}' was requested but CUDA is not available on this machine "
                            f"(torch {torch.__version__}); use device 'cpu' or 'auto'")
        device = torch.device(name)
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise UserError(f"device '{name}' does not exist: {torch.cuda.device_count()} CUDA device(s)")
        return device
    raise UserError(f"unknown device '{name}': expected 'auto', 'cpu', 'cuda' or 'cuda:N'")
