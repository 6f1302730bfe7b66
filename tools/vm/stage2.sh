#!/bin/bash
# The VM's second stage, PID 1 in the guest's root (the host's / under a RAM overlay): the Python
# images mounted, vcan0 made, the command run with its output on ttyS1 (stdout) and ttyS2 (stderr),
# its status and times written back to the control folder, and the VM powered off.
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin HOME=/root LANG=C.UTF-8 TERM=dumb
export SDINS_IN_VM=1
C=/run/vmctl
mkdir -p /dev/pts /dev/shm
mount -t devpts -o gid=5,mode=620,ptmxmode=666 devpts /dev/pts
mount -t tmpfs -o mode=1777 shm /dev/shm
hostname sdins-vm
ip link set lo up
stty -F /dev/ttyS1 raw -echo
stty -F /dev/ttyS2 raw -echo
if [ -s $C/images ]; then
  modprobe virtio_blk 2> /dev/null
  modprobe ext4 2> /dev/null
  while read -r serial dir; do
    for b in /sys/block/vd*; do
      if [ "$(cat "$b/serial" 2> /dev/null)" = "$serial" ]; then
        mount -t ext4 -o ro,noload "/dev/${b##*/}" "$dir" || echo "stage2: cannot mount the image $serial on $dir" > /dev/ttyS2
      fi
    done
  done < $C/images
fi
cd "$(cat $C/workdir)"
if [ "$(cat $C/vcan)" = 1 ]; then
  tools/setup_vcan.sh vcan0 > /dev/null 2> /dev/ttyS2 || echo "stage2: tools/setup_vcan.sh failed" > /dev/ttyS2
fi
up=$(cut -d' ' -f1 /proc/uptime)
s=$(date +%s.%N)
bash $C/cmd.sh < /dev/null > /dev/ttyS1 2> /dev/ttyS2
rc=$?
echo "$up $s $(date +%s.%N)" > $C/t_cmd
echo $rc > $C/rc
sync
echo o > /proc/sysrq-trigger
sleep 10
