"""PyTorch reference of the vigil network (services/model/MODEL.md): model, loss, data,
training, export and parity fixtures."""
