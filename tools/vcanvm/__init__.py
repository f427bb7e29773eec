"""tools/vcan-vm: run a command in a throwaway QEMU VM with vcan0/vcan1 (see docs/vcan-vm.md)."""
