//! Where the name server is: YARP's `yarp.conf` rules (`NameConfig.cpp`).

use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;

/// The name server's address as configured.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NameServerConfig {
    /// Host name or address.
    pub host: String,
    /// TCP port.
    pub port: u16,
    /// Mode word (`yarp`, or `ros` for a ROS master; only `yarp` is supported).
    pub mode: String,
}

/// Errors finding or parsing the configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfError {
    /// No configuration file.
    #[error("no name server configured: {0} does not exist (write `127.0.0.1 10000` into it, or run `yarp-lite server --write`)")]
    Missing(PathBuf),
    /// The file exists but is not `host port [mode]`.
    #[error("{path}: cannot parse {content:?} as `host port [mode]`")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What it holds.
        content: String,
    },
    /// The host does not resolve.
    #[error("name server host {0} does not resolve")]
    Unresolvable(String),
    /// I/O error reading or writing the file.
    #[error("{0}: {1}")]
    Io(PathBuf, std::io::Error),
}

impl NameServerConfig {
    /// The configuration directory: `$YARP_CONFIG_HOME`, else `$XDG_CONFIG_HOME/yarp`, else
    /// `~/.config/yarp`.
    pub fn dir() -> PathBuf {
        if let Some(d) = std::env::var_os("YARP_CONFIG_HOME").filter(|s| !s.is_empty()) {
            return PathBuf::from(d);
        }
        if let Some(d) = std::env::var_os("XDG_CONFIG_HOME").filter(|s| !s.is_empty()) {
            return PathBuf::from(d).join("yarp");
        }
        let home = std::env::var_os("HOME").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("."));
        home.join(".config").join("yarp")
    }

    /// The current namespace: `$YARP_NAMESPACE`, else the first word of
    /// `yarp_namespace.conf`, else `/root`.
    pub fn namespace() -> String {
        if let Ok(ns) = std::env::var("YARP_NAMESPACE") {
            if !ns.is_empty() {
                return ns;
            }
        }
        if let Ok(s) = std::fs::read_to_string(Self::dir().join("yarp_namespace.conf")) {
            if let Some(w) = s.split_whitespace().next() {
                return w.to_string();
            }
        }
        "/root".to_string()
    }

    /// The file for `namespace`: `yarp.conf` for `/root`, else the namespace with every
    /// non-alphanumeric character turned into `_`, plus `.conf`.
    pub fn file_for(namespace: &str) -> PathBuf {
        let name = if namespace == "/root" {
            "yarp.conf".to_string()
        } else {
            let mut s: String = namespace.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }).collect();
            s.push_str(".conf");
            s
        };
        Self::dir().join(name)
    }

    /// Parses `host port [mode]`, or an ini-style file with `host`, `port`, `mode` keys.
    pub fn parse(content: &str) -> Option<NameServerConfig> {
        let words: Vec<&str> = content.split_whitespace().collect();
        if words.len() >= 2 {
            if let Ok(port) = words[1].parse() {
                return Some(NameServerConfig {
                    host: words[0].to_string(),
                    port,
                    mode: words.get(2).unwrap_or(&"yarp").to_string(),
                });
            }
        }
        let mut host = None;
        let mut port = None;
        let mut mode = "yarp".to_string();
        for line in content.lines() {
            let mut it = line.split_whitespace();
            match (it.next(), it.next()) {
                (Some("host"), Some(h)) => host = Some(h.to_string()),
                (Some("port"), Some(p)) => port = p.parse().ok(),
                (Some("mode"), Some(m)) => mode = m.to_string(),
                _ => {}
            }
        }
        Some(NameServerConfig { host: host?, port: port?, mode })
    }

    /// Reads the configuration of the current namespace.
    pub fn load() -> Result<NameServerConfig, ConfError> {
        let path = Self::file_for(&Self::namespace());
        let content = match std::fs::read_to_string(&path) {
            Ok(c) => c,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(ConfError::Missing(path)),
            Err(e) => return Err(ConfError::Io(path, e)),
        };
        Self::parse(&content).ok_or(ConfError::Malformed { path, content })
    }

    /// Writes this configuration as the current namespace's file (what `yarp conf` does).
    pub fn save(&self) -> Result<PathBuf, ConfError> {
        let path = Self::file_for(&Self::namespace());
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(|e| ConfError::Io(d.to_path_buf(), e))?;
        }
        std::fs::write(&path, format!("{} {} {}\n", self.host, self.port, self.mode))
            .map_err(|e| ConfError::Io(path.clone(), e))?;
        Ok(path)
    }

    /// Resolves to a socket address.
    pub fn addr(&self) -> Result<SocketAddr, ConfError> {
        (self.host.as_str(), self.port)
            .to_socket_addrs()
            .ok()
            .and_then(|mut it| it.next())
            .ok_or_else(|| ConfError::Unresolvable(self.host.clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_plain_and_ini_forms() {
        let c = NameServerConfig::parse("127.0.0.1 10000 yarp\n").unwrap();
        assert_eq!((c.host.as_str(), c.port, c.mode.as_str()), ("127.0.0.1", 10000, "yarp"));
        let c = NameServerConfig::parse("[name]\nhost 10.0.0.1\nport 10001\n").unwrap();
        assert_eq!((c.host.as_str(), c.port), ("10.0.0.1", 10001));
        assert!(NameServerConfig::parse("garbage").is_none());
    }

    #[test]
    fn namespace_file_names_follow_yarp() {
        assert!(NameServerConfig::file_for("/root").ends_with("yarp.conf"));
        assert!(NameServerConfig::file_for("/myns").ends_with("_myns.conf"));
    }
}
