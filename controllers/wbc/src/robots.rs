//! The robots `wbc` drives: the simulated iCub in this process, a robot served by another
//! process (found through the name server of `yarp.conf`), or the simulated iCub served by a
//! `robot-interface` child process of our own on a private name server.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use devices::whole_body::{WholeBody, WholeBodyConfig};
use devices::Network;
use sim_device::{SimConfig, SimRobot};
use yarp_lite::name::NameServer;

/// The iCub model the simulator and the controllers share (icub-models' iCubGazeboV2_5):
/// found, or installed with pip, saying so.
pub fn ensure_model() -> Result<()> {
    let found = || wbi::icub::find_model(None, "iCubGazeboV2_5").map(|p| p.is_file()).unwrap_or(false);
    if found() {
        return Ok(());
    }
    eprintln!("wbc: the iCub model was not found; installing it with `python3 -m pip install icub-models`");
    let st = Command::new("python3").args(["-m", "pip", "install", "-q", "icub-models"]).status();
    match st {
        Ok(s) if s.success() => {}
        _ => bail!("could not install icub-models: install it (`pip install icub-models`) or set ICUB_URDF"),
    }
    if !found() {
        bail!("icub-models is installed but its iCubGazeboV2_5 URDF was not found; set ICUB_URDF");
    }
    Ok(())
}

/// The WBI over the simulated iCub's boards and F/T servers as a remote client sees them,
/// under the robot's prefix `robot` (e.g. `/icubSim`), our ports under `local`. With
/// `WBC_PARTS` set in the environment, the five parts even where `all_joints` is served.
/// The model keeps the thesis's 23 joints; joints the robot serves beyond them (the neck and
/// wrists of `icub-sim-full.toml`) are locked where they are measured now, as their firmware
/// holds them.
pub fn remote_icub(net: &Network, robot: &str, local: &str) -> Result<WholeBody> {
    let others = devices::whole_body::measured_other_joints(net, robot, local, &wbi::icub::THESIS_JOINTS)
        .context("reading the positions of the joints the model locks")?;
    let locked: Vec<(&str, f64)> = others.iter().map(|(n, q)| (n.as_str(), *q)).collect();
    let model = wbi::icub::load_model_locked(None, None, false, &locked).context("loading the iCub model")?;
    let parts = std::env::var_os("WBC_PARTS").map(|_| &devices::whole_body::ICUB_PARTS[..]);
    Ok(devices::whole_body::remote_icub(net, model, robot, local, parts, WholeBodyConfig::default())?)
}

/// The WBI over a simulator in this process, its base estimated as a remote client's is
/// (the world at the left sole's frame at the start).
pub fn local_icub(sim: SimConfig) -> Result<WholeBody> {
    Ok(sim_device::whole_body::whole_body_with(SimRobot::new(sim)?, WholeBodyConfig::default())?)
}

/// A child process stopped when dropped: SIGTERM first (a server then unregisters its
/// ports), SIGKILL after 3 s.
pub struct ChildProcess(pub Child);

impl ChildProcess {
    /// Sends SIGTERM (the guard still reaps the process).
    pub fn terminate(&self) {
        // SAFETY: signals a child we own; its pid stays valid until it is reaped.
        unsafe {
            libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM);
        }
    }
}

impl Drop for ChildProcess {
    fn drop(&mut self) {
        if let Ok(Some(_)) = self.0.try_wait() {
            return;
        }
        self.terminate();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(3) {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The simulated iCub served by a `wbc serve` child process (`robot-interface` with its
/// `icub-sim.toml`) on a name server of our own on 127.0.0.1. Dropping it stops the server,
/// then the name server.
pub struct ServedRobot {
    /// The network of the private name server.
    pub net: Network,
    /// The server process.
    pub process: ChildProcess,
    dir: PathBuf,
    _name_server: NameServer,
}

impl ServedRobot {
    /// Starts `exe serve` (`exe`: the `wbc` executable) on `icub-sim.toml` with `edit`
    /// applied to its text; returns once its clock is registered (at most 60 s). The served
    /// process is stopped when this is dropped, or when the thread that called this exits.
    pub fn start(exe: &Path, edit: impl Fn(String) -> String, stdout: Stdio) -> Result<ServedRobot> {
        let ns = NameServer::start_blocking("127.0.0.1:0".parse()?, None).context("starting a name server")?;
        let net = Network::with_name_server(ns.addr());
        let dir = std::env::temp_dir().join(format!("wbc-{}-{}", std::process::id(), ns.addr().port()));
        std::fs::create_dir_all(&dir)?;
        let cfg = dir.join("icub-sim.toml");
        let text = robot_interface::ICUB_SIM_TOML.replacen(
            "[network]",
            &format!("[network]\nname_server = \"{}\"", ns.addr()),
            1,
        );
        std::fs::write(&cfg, edit(text))?;
        let mut cmd = Command::new(exe);
        cmd.args(["serve", "--config"]).arg(&cfg).stdout(stdout).stderr(Stdio::inherit());
        // The served robot ends with us, however we end (a kill included): it gets SIGTERM
        // (and unregisters its ports) when the thread that started it exits. A robot left
        // running republishes its state every 5 ms for nobody, on the CPU of what runs next.
        let parent = std::process::id();
        // SAFETY: between fork and exec the child calls only async-signal-safe functions
        // (prctl, getppid, _exit) and allocates nothing.
        unsafe {
            use std::os::unix::process::CommandExt;
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The parent died before the prctl: nothing would signal us.
                if libc::getppid() as u32 != parent {
                    libc::_exit(1);
                }
                Ok(())
            });
        }
        let mut process = ChildProcess(cmd.spawn().with_context(|| format!("starting {} serve", exe.display()))?);
        let t0 = Instant::now();
        while net.client().and_then(|c| c.query("/clock/rpc").ok().flatten()).is_none() {
            if let Ok(Some(st)) = process.0.try_wait() {
                bail!("the robot-interface process exited ({st}) before serving its clock");
            }
            if t0.elapsed() > Duration::from_secs(60) {
                bail!("the robot-interface process did not come up in 60 s");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        // Fields drop in declaration order: the process (its ports unregistered) before the
        // name server.
        Ok(ServedRobot { net, process, dir, _name_server: ns })
    }
}

impl Drop for ServedRobot {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
