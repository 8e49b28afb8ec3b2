#!/bin/busybox sh
# /init of the vcan VM's initramfs (scripts/vcan_vm/vm.py builds it): load the CAN and 9p
# modules, mount the host's root read-only over 9p with RAM where programs write, mount the
# writable results share, run the host's job in that root, send its exit status through the
# second serial port and power off.  The guest has no network device (qemu -nic none): the
# only interfaces are lo and the CAN ones the job creates.
/bin/busybox mkdir -p /proc /sys /dev /newroot
/bin/busybox mount -t proc proc /proc
/bin/busybox mount -t sysfs sysfs /sys
/bin/busybox mount -t devtmpfs devtmpfs /dev
export PATH=/bin
/bin/busybox --install -s /bin

fail() {
    echo "vcan-vm init: $*" > /dev/console
    echo "exit 125 $*" > /dev/ttyS1
    sync
    poweroff -f
}

while read -r ko; do
    insmod "/modules/$ko" || fail "insmod $ko failed"
done < /modules/order

mount -t 9p -o trans=virtio,version=9p2000.L,ro,cache=loose,msize=512000 hostroot /newroot \
    || fail "cannot mount the host root over 9p"
R=/newroot
mount -t proc proc $R/proc
mount -t sysfs sysfs $R/sys
mount -t devtmpfs devtmpfs $R/dev
mkdir -p $R/dev/shm $R/dev/pts
mount -t tmpfs -o mode=1777 shm $R/dev/shm          # POSIX semaphores and shared memory (multiprocessing)
mount -t devpts devpts $R/dev/pts
# RAM where programs write, over what the host has there (a clone in /tmp stays visible):
# an overlay with the host's folder below and a tmpfs above; a plain tmpfs if that fails.
# HOME is /tmp/home; /root stays as it is (a venv's python may live there).
mkdir -p /ovl && mount -t tmpfs -o mode=755 ovl /ovl
for d in tmp var/tmp run; do
    [ -d $R/$d ] || continue
    n=$(echo $d | tr / _)
    mkdir -p /ovl/$n/up /ovl/$n/work && chmod 1777 /ovl/$n/up
    mount -t overlay -o lowerdir=$R/$d,upperdir=/ovl/$n/up,workdir=/ovl/$n/work overlay $R/$d \
        || mount -t tmpfs -o mode=1777 tmpfs $R/$d
done
mkdir -p $R/run/vcan-vm
mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000 results $R/run/vcan-vm \
    || fail "cannot mount the results share"

chroot $R /bin/sh /run/vcan-vm/job.sh > /dev/console 2>&1
rc=$?
sync
echo "exit $rc" > /dev/ttyS1
umount $R/run/vcan-vm
poweroff -f
