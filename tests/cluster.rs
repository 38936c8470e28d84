//! Studies on a real scheduler: a single-node Slurm (slurmctld, slurmd and munge from
//! Debian's packages, configured here in a scratch directory) runs the README's job array,
//! `scripts/slurm-robust.sbatch`, and the merged shards equal one run of the study.
mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// The daemons of the scratch cluster and its directory, stopped and removed on drop.
struct Cluster {
    children: Vec<Child>,
    dir: PathBuf,
    conf: PathBuf,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        for c in self.children.iter_mut().rev() {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The path of a tool on PATH or in the system directories Debian puts daemons in.
fn tool(name: &str) -> Option<PathBuf> {
    let path = std::env::var("PATH").unwrap_or_default();
    let found = path
        .split(':')
        .chain(["/usr/sbin", "/usr/bin", "/sbin"])
        .map(|d| Path::new(d).join(name))
        .find(|p| p.is_file());
    found
}

fn output_of(cmd: &mut Command) -> String {
    let o = cmd.output().expect("run a cluster tool");
    assert!(
        o.status.success(),
        "{cmd:?}: {}{}",
        common::text(&o.stdout),
        common::text(&o.stderr)
    );
    common::text(&o.stdout)
}

impl Cluster {
    /// munged, slurmctld and slurmd of one node, on ports of this test process.
    fn start(t: &Tools) -> Cluster {
        let dir = std::env::temp_dir().join(format!("levsim-slurm-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        for d in ["state", "spool", "munge", "work"] {
            std::fs::create_dir_all(dir.join(d)).unwrap();
        }
        let munge = dir.join("munge");
        chmod(&munge, 0o700);
        let key = munge.join("munge.key");
        output_of(
            Command::new(&t.mungekey)
                .arg("--create")
                .arg(format!("--keyfile={}", key.display())),
        );
        chmod(&key, 0o600);
        let socket = munge.join("munge.sock");
        let mut cluster = Cluster {
            children: Vec::new(),
            conf: dir.join("slurm.conf"),
            dir,
        };
        let quiet = |c: &mut Command| {
            c.stdout(Stdio::null()).stderr(Stdio::null());
        };
        let mut m = Command::new(&t.munged);
        m.args(["-F", "-f"])
            .arg(format!("--key-file={}", key.display()))
            .arg(format!("--socket={}", socket.display()))
            .arg(format!("--pid-file={}", munge.join("munged.pid").display()))
            .arg(format!("--log-file={}", munge.join("munged.log").display()))
            .arg(format!(
                "--seed-file={}",
                munge.join("munged.seed").display()
            ));
        quiet(&mut m);
        cluster.children.push(m.spawn().expect("start munged"));
        common::wait_until("munged's socket", Duration::from_secs(20), || {
            socket.exists().then_some(())
        });
        std::fs::write(&cluster.conf, slurm_conf(&cluster.dir, &socket)).unwrap();
        for daemon in [&t.slurmctld, &t.slurmd] {
            let mut c = Command::new(daemon);
            c.arg("-D").arg("-f").arg(&cluster.conf);
            quiet(&mut c);
            cluster
                .children
                .push(c.spawn().expect("start a Slurm daemon"));
            std::thread::sleep(Duration::from_millis(500));
        }
        let conf = cluster.conf.clone();
        let sinfo = t.sinfo.clone();
        common::wait_until("the node to be idle", Duration::from_secs(60), || {
            let o = Command::new(&sinfo)
                .args(["-h", "-o", "%T"])
                .env("SLURM_CONF", &conf)
                .output()
                .ok()?;
            common::text(&o.stdout).contains("idle").then_some(())
        });
        cluster
    }
}

fn chmod(path: &Path, mode: u32) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
}

/// One node named as `hostname -s`, two CPUs, no accounting, no cgroups, as the user running.
fn slurm_conf(dir: &Path, socket: &Path) -> String {
    let host = output_of(Command::new("hostname").arg("-s"))
        .trim()
        .to_string();
    let user = output_of(Command::new("id").arg("-un")).trim().to_string();
    let port = 20_000 + std::process::id() % 20_000;
    let d = dir.display();
    format!(
        "ClusterName=levsimtest\n\
         SlurmctldHost={host}(127.0.0.1)\n\
         AuthType=auth/munge\nAuthInfo=socket={socket}\nCredType=cred/munge\n\
         SlurmUser={user}\nSlurmdUser={user}\n\
         SlurmctldPort={port}\nSlurmdPort={}\n\
         StateSaveLocation={d}/state\nSlurmdSpoolDir={d}/spool\n\
         SlurmctldPidFile={d}/slurmctld.pid\nSlurmdPidFile={d}/slurmd.pid\n\
         SlurmctldLogFile={d}/slurmctld.log\nSlurmdLogFile={d}/slurmd.log\n\
         ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\n\
         SelectType=select/cons_tres\nSelectTypeParameters=CR_Core\n\
         MpiDefault=none\nJobAcctGatherType=jobacct_gather/none\n\
         AccountingStorageType=accounting_storage/none\nReturnToService=2\n\
         NodeName={host} NodeAddr=127.0.0.1 CPUs=2 State=UNKNOWN\n\
         PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n",
        port + 1,
        socket = socket.display(),
    )
}

/// The cluster tools, all found.
struct Tools {
    munged: PathBuf,
    mungekey: PathBuf,
    slurmctld: PathBuf,
    slurmd: PathBuf,
    sbatch: PathBuf,
    sinfo: PathBuf,
}

fn tools() -> Option<Tools> {
    Some(Tools {
        munged: tool("munged")?,
        mungekey: tool("mungekey")?,
        slurmctld: tool("slurmctld")?,
        slurmd: tool("slurmd")?,
        sbatch: tool("sbatch")?,
        sinfo: tool("sinfo")?,
    })
}

#[test]
fn a_slurm_job_array_of_shards_merges_to_one_run() {
    let Some(t) = tools() else {
        common::oracle_missing(
            "Slurm (slurmctld, slurmd, sbatch, sinfo) and munge",
            "apt-get install slurm-wlm munge; .ci/run installs them",
        );
        return;
    };
    let _serial = common::serial();
    let cluster = Cluster::start(&t);
    let work = cluster.dir.join("work");
    let levsim = common::bin_path("levsim");
    let (samples, seed) = ("16", "7");
    // one run of the study
    let one_path = work.join("one.json");
    output_of(
        common::bin("levsim")
            .args(["robust", "--samples", samples, "--seed", seed, "-o"])
            .arg(&one_path),
    );
    // the README's job array, 4 tasks of 1 CPU on the 2-CPU node
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm-robust.sbatch");
    let sbatch = Command::new(&t.sbatch)
        .args(["--wait", "--array=1-4"])
        .arg(format!("--chdir={}", work.display()))
        .arg(format!("--output={}/slurm-%a.out", work.display()))
        .arg(format!(
            "--export=ALL,SAMPLES={samples},SEED={seed},LEVSIM={}",
            levsim.display()
        ))
        .arg(&script)
        .env("SLURM_CONF", &cluster.conf)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let o = common::wait_output(sbatch, Duration::from_secs(600));
    let logs: String = (1..=4)
        .map(|k| std::fs::read_to_string(work.join(format!("slurm-{k}.out"))).unwrap_or_default())
        .collect();
    assert!(
        o.status.success(),
        "sbatch: {}{}\n{logs}",
        common::text(&o.stdout),
        common::text(&o.stderr)
    );
    let parts: Vec<PathBuf> = (1..=4)
        .map(|k| work.join(format!("part-{k}.json")))
        .collect();
    for (k, p) in parts.iter().enumerate() {
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
        // task k+1 of the array 1-4 is shard k+1 of 4
        assert_eq!(v["shard"]["k"], k as u64 + 1, "{}", p.display());
        assert_eq!(v["shard"]["n"], 4);
    }
    let merged = work.join("result.json");
    output_of(
        common::bin("levsim")
            .args(["robust", "merge"])
            .args(&parts)
            .arg("-o")
            .arg(&merged),
    );
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&merged).unwrap()).unwrap();
    let one: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&one_path).unwrap()).unwrap();
    assert_eq!(m, one, "the merged job array differs from one run");
    assert_eq!(one["summary"]["evaluated"], 16);
}
