//! Network namespaces made for a test, removed when it ends.

use std::process::Command;

/// A network namespace with its loopback up, deleted (with what runs in it) when dropped.
pub struct Namespace(pub String);

fn sh(cmd: &str) -> Result<(), String> {
    let out = Command::new("sh").args(["-c", cmd]).output().map_err(|e| format!("sh: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!("`{cmd}`: {}", String::from_utf8_lossy(&out.stderr).trim()))
    }
}

impl Namespace {
    /// Creates `name` (deleting a namespace of that name a crashed run left) with `lo` up.
    pub fn create(name: &str) -> Result<Namespace, String> {
        let _ = sh(&format!("ip netns del {name} 2>/dev/null"));
        sh(&format!("ip netns add {name}"))?;
        let ns = Namespace(name.to_string());
        ns.run(&format!("ip netns exec {name} ip link set lo up"))?;
        Ok(ns)
    }

    /// Runs a shell command (on the host, e.g. `ip -n NAME ...`); an error says why.
    pub fn run(&self, cmd: &str) -> Result<(), String> {
        sh(cmd)
    }

    /// `prog` to be run inside the namespace.
    pub fn command(&self, prog: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.0]).arg(prog);
        c
    }
}

impl Drop for Namespace {
    fn drop(&mut self) {
        // The processes inside were started by the test's guards, which drop first.
        let _ = Command::new("ip").args(["netns", "del", &self.0]).status();
    }
}
