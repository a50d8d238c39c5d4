//! Real YARP's command-line tools pointed at a given name server.

use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::process::TempDir;

/// Real YARP's tools in `bin`, configured (a private `YARP_CONFIG_HOME` whose `yarp.conf`
/// names the server) to use the name server at `name_server`.
pub struct YarpTools {
    bin: PathBuf,
    conf: TempDir,
}

impl YarpTools {
    /// Tools of `bin` (see [`crate::refs::require_real_yarp`]) using `name_server`; `tag`
    /// names the configuration directory.
    pub fn new(bin: PathBuf, name_server: SocketAddr, tag: &str) -> YarpTools {
        let conf = TempDir::new(&format!("yarp-conf-{tag}"));
        let text = format!("{} {} yarp\n", name_server.ip(), name_server.port());
        std::fs::write(conf.path().join("yarp.conf"), text).expect("writing yarp.conf");
        YarpTools { bin, conf }
    }

    /// The configuration directory (`YARP_CONFIG_HOME`), for programs of one's own.
    pub fn config_home(&self) -> &Path {
        self.conf.path()
    }

    /// The tools' directory.
    pub fn bin(&self) -> &Path {
        &self.bin
    }

    /// `tool args...` (`yarp`, `yarpdev`, ...) with the configuration, uncoloured output, and
    /// the device plugins' descriptions found beside the build.
    pub fn command(&self, tool: &str, args: &[&str]) -> Command {
        let mut c = Command::new(self.bin.join(tool));
        c.args(args)
            .env("YARP_CONFIG_HOME", self.conf.path())
            .env_remove("YARP_NAMESPACE")
            .env("YARP_COLORED_OUTPUT", "0")
            .env("YARP_DATA_DIRS", self.bin.join("../share/yarp"));
        c
    }

    /// Where the name server says `port` is, asked with `yarp name query`.
    pub fn query(&self, port: &str) -> Option<SocketAddr> {
        let out = self.command("yarp", &["name", "query", port]).output().ok()?;
        parse_registration(&String::from_utf8_lossy(&out.stdout))
    }

    /// Waits until `port` is registered and accepts connections (real YARP registers a
    /// name before it listens); panics after `limit`.
    pub fn wait_registered(&self, port: &str, limit: Duration) {
        let t0 = Instant::now();
        loop {
            if let Some(addr) = self.query(port) {
                if TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_ok() {
                    return;
                }
            }
            assert!(t0.elapsed() < limit, "{port} was not registered and listening within {limit:?}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// The address in a name server's registration line
/// (`registration name /p ip 127.0.0.1 port 10002 type tcp`).
pub fn parse_registration(text: &str) -> Option<SocketAddr> {
    let words: Vec<&str> = text.split_whitespace().collect();
    let after = |key: &str| words.windows(2).find(|w| w[0] == key).map(|w| w[1]);
    let (ip, port) = (after("ip")?, after("port")?.parse::<u16>().ok()?);
    format!("{ip}:{port}").parse().ok().filter(|a: &SocketAddr| a.port() != 0)
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_registration_line_gives_its_address() {
        let t = "registration name /p ip 127.0.0.1 port 10002 type tcp\n*** end of message";
        assert_eq!(super::parse_registration(t), Some("127.0.0.1:10002".parse().unwrap()));
        assert_eq!(super::parse_registration("*** end of message"), None);
        assert_eq!(super::parse_registration("registration name /p ip none port 0 type tcp"), None);
    }
}
