"""Test hosts as Linux network namespaces: ``ip netns`` + veth pairs + a bridge, nftables for loss and cuts.

``Lab(['robot', 'workstation', 'recorder'])`` creates one namespace per host (``lo`` up and
``eth0`` with 10.231.0.<k>/24, k = 1, 2, ...) and a switch namespace whose bridge joins the
``eth0`` of every host. Everything lives inside namespaces this lab creates, on addresses it
creates there; the machine's own interfaces are never touched. ``lab.loss(host, percent)`` drops
that share of the packets arriving on the host's ``eth0`` (nftables ``numgen random``), so a
packet between two hosts crosses exactly one lossy hop; ``lab.cut(host)`` / ``lab.restore(host)``
drop / pass all of its traffic. ``lab.popen(host, argv, env)`` starts a process in a host.

The namespaces are deleted on exit, on failure, at interpreter exit, and by the next lab for
namespaces left by a killed run (their name carries the pid). Needs root (CI runs as root);
:func:`lab_unavailable` gives the reason otherwise (the tests skip with it). nftables is
installed by :func:`ensure_nft` through apt-get when missing (the project's test and bench
bootstrap; Debian package ``nftables``). Used by test/test_multihost.py and bench/bench_multihost.py.
"""

import atexit
import os
import re
import shutil
import subprocess
from pathlib import Path
from typing import Dict, List, Optional, Sequence

PREFIX = 'vsat'
SUBNET = '10.231.0'
REPO = Path(__file__).resolve().parent.parent
_LIVE: List['Lab'] = []


def _run(*args: str, check: bool = True, timeout: float = 30.0) -> subprocess.CompletedProcess:
    res = subprocess.run(list(args), capture_output=True, text=True, timeout=timeout)
    if check and res.returncode != 0:
        raise RuntimeError(f'{" ".join(args)}: {res.stderr.strip() or res.stdout.strip()}')
    return res


def ensure_nft() -> Optional[str]:
    """Path of ``nft``, installing Debian's nftables with apt-get (as root) when missing; None if impossible."""
    found = shutil.which('nft') or (os.path.exists('/usr/sbin/nft') and '/usr/sbin/nft')
    if found or os.geteuid() != 0 or not shutil.which('apt-get'):
        return found or None
    env = dict(os.environ, DEBIAN_FRONTEND='noninteractive')
    for step in (['apt-get', 'install', '-y', '-q', 'nftables'],
                 ['apt-get', 'update', '-q'], ['apt-get', 'install', '-y', '-q', 'nftables']):
        ok = subprocess.run(step, capture_output=True, env=env, timeout=600).returncode == 0
        if ok and step[1] == 'install':
            break
    return shutil.which('nft') or (os.path.exists('/usr/sbin/nft') and '/usr/sbin/nft') or None


def lab_unavailable() -> str:
    """'' when namespace labs can run here, else the reason."""
    if os.geteuid() != 0:
        return 'network-namespace hosts need root (ip netns); CI runs as root'
    if not shutil.which('ip'):
        return 'iproute2 (ip) is not installed'
    probe = f'{PREFIX}{os.getpid()}_probe'
    res = _run('ip', 'netns', 'add', probe, check=False)
    if res.returncode != 0:
        return f'ip netns add failed: {res.stderr.strip()}'
    _run('ip', 'netns', 'del', probe, check=False)
    if not ensure_nft():
        return 'nftables (nft) is missing and could not be installed with apt-get'
    return ''


def remove_stale() -> None:
    """Delete namespaces of earlier labs whose process is gone (only ours: prefix + dead pid)."""
    listing = _run('ip', 'netns', 'list', check=False).stdout
    for name in re.findall(rf'^({PREFIX}(\d+)_\w+)', listing, re.M):
        ns, pid = name
        if not Path(f'/proc/{pid}').exists():
            _run('ip', 'netns', 'del', ns, check=False)


class Lab:
    """Hosts on one bridged subnet; see the module docstring."""

    def __init__(self, hosts: Sequence[str]):
        self.hosts = list(hosts)
        self.tag = f'{PREFIX}{os.getpid()}'
        self.ns: Dict[str, str] = {h: f'{self.tag}_{h}' for h in self.hosts}
        self.addr: Dict[str, str] = {h: f'{SUBNET}.{k + 1}' for k, h in enumerate(self.hosts)}
        self.switch = f'{self.tag}_switch'
        self.procs: List[subprocess.Popen] = []
        self.nft = ensure_nft() or 'nft'

    def __enter__(self) -> 'Lab':
        remove_stale()
        _LIVE.append(self)
        try:
            self._create()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _create(self) -> None:
        sw = self.switch
        _run('ip', 'netns', 'add', sw)
        _run('ip', '-n', sw, 'link', 'add', 'br0', 'type', 'bridge', 'mcast_snooping', '0')
        _run('ip', '-n', sw, 'link', 'set', 'br0', 'up')
        for k, host in enumerate(self.hosts):
            ns = self.ns[host]
            _run('ip', 'netns', 'add', ns)
            _run('ip', '-n', ns, 'link', 'set', 'lo', 'up')
            # the veth pair is created inside the switch namespace, one end moved into the host
            _run('ip', '-n', sw, 'link', 'add', f'p{k}', 'type', 'veth', 'peer', 'name', 'eth0', 'netns', ns)
            _run('ip', '-n', sw, 'link', 'set', f'p{k}', 'master', 'br0', 'up')
            _run('ip', '-n', ns, 'addr', 'add', f'{self.addr[host]}/24', 'dev', 'eth0')
            _run('ip', '-n', ns, 'link', 'set', 'eth0', 'up', 'multicast', 'on')
            self._nft(host, 'add table inet vsa')
            for chain, hook in (('input', 'input'), ('output', 'output')):
                self._nft(host, f'add chain inet vsa {chain} {{ type filter hook {hook} priority 0 ; policy accept ; }}')

    def _nft(self, host: str, rule: str) -> None:
        _run('ip', 'netns', 'exec', self.ns[host], self.nft, *rule.split())

    # ---- faults
    def loss(self, host: str, percent: int) -> None:
        """Drop ``percent`` % (random, per packet) of what arrives on the host's eth0; 0 removes it."""
        self._nft(host, 'flush chain inet vsa input')
        if percent:
            self._nft(host, f'add rule inet vsa input iifname eth0 numgen random mod 100 < {int(percent)} counter drop')

    def cut(self, host: str) -> None:
        """Cut the host's link: drop everything in and out of its eth0."""
        self._nft(host, 'flush chain inet vsa input')
        self._nft(host, 'flush chain inet vsa output')
        self._nft(host, 'add rule inet vsa input iifname eth0 drop')
        self._nft(host, 'add rule inet vsa output oifname eth0 drop')

    def restore(self, host: str) -> None:
        self._nft(host, 'flush chain inet vsa input')
        self._nft(host, 'flush chain inet vsa output')

    def counters(self, host: str) -> str:
        return _run('ip', 'netns', 'exec', self.ns[host], self.nft, 'list', 'ruleset').stdout

    # ---- processes
    def env(self, host: str, base: Optional[Dict[str, str]] = None, config: str = 'unicast') -> Dict[str, str]:
        """Environment for a process on ``host``: the shipped example Cyclone config for ``config``
        ('unicast': peers = the other hosts; 'multicast'; 'loopback': the default, CYCLONEDDS_URI unset)."""
        env = dict(os.environ if base is None else base)
        env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
        env['PYTHONUNBUFFERED'] = '1'
        for key in ('VSA_CUBEBOT_DDS_ADDRESS', 'VSA_CUBEBOT_DDS_PEER', 'VSA_CUBEBOT_DDS_PEER2',
                    'VSA_CUBEBOT_DDS_INTERFACE', 'CYCLONEDDS_URI'):
            env.pop(key, None)
        if config == 'unicast':
            others = [self.addr[h] for h in self.hosts if h != host]
            env['VSA_CUBEBOT_DDS_ADDRESS'] = self.addr[host]
            env['VSA_CUBEBOT_DDS_PEER'] = others[0]
            if len(others) > 1:
                env['VSA_CUBEBOT_DDS_PEER2'] = others[1]
            env['CYCLONEDDS_URI'] = f'file://{REPO}/config/cyclonedds_unicast_peers.xml'
        elif config == 'multicast':
            env['VSA_CUBEBOT_DDS_INTERFACE'] = 'eth0'
            env['CYCLONEDDS_URI'] = f'file://{REPO}/config/cyclonedds_multicast_lan.xml'
        elif config != 'loopback':
            raise ValueError(config)
        return env

    def popen(self, host: str, argv: Sequence[str], env: Dict[str, str], **kwargs) -> subprocess.Popen:
        kwargs.setdefault('stdout', subprocess.PIPE)
        kwargs.setdefault('stderr', subprocess.PIPE)
        proc = subprocess.Popen(['ip', 'netns', 'exec', self.ns[host], *argv], env=env, text=True,
                                stdin=subprocess.DEVNULL, **kwargs)
        self.procs.append(proc)
        return proc

    def run(self, host: str, argv: Sequence[str], env: Dict[str, str], timeout: float = 120.0) -> subprocess.CompletedProcess:
        return subprocess.run(['ip', 'netns', 'exec', self.ns[host], *argv], env=env, text=True,
                              capture_output=True, timeout=timeout)

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
                try:
                    proc.communicate(timeout=10)
                except subprocess.TimeoutExpired:
                    pass
        self.procs.clear()
        for ns in [*self.ns.values(), self.switch]:
            _run('ip', 'netns', 'del', ns, check=False)
        if self in _LIVE:
            _LIVE.remove(self)


@atexit.register
def _cleanup() -> None:
    for lab in list(_LIVE):
        lab.close()
