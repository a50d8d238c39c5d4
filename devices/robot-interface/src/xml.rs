//! yarprobotinterface's XML robot files, read into an [`InterfaceConfig`].
//!
//! What is read (anything else is an error naming the file, the line and the element):
//!
//! - `<robot name portprefix build>` (and `xmlns:xi`), with an optional `<params>` of
//!   `<param name>` (ours: `name_server`, `serve_name_server`) and `<devices>`;
//! - `<devices file="...">` and `<xi:include href="...">`, resolved relative to the including
//!   file; an included file's root is `<devices>` or `<device>`;
//! - `<device name type>` with `<param name>value</param>`, `<group name>` (a sub-table),
//!   `<paramlist name><elem name>value</elem></paramlist>`, and `<action phase="startup"
//!   type="attach">` with `<paramlist name="networks">` (`<action phase="shutdown"
//!   type="detach">` is accepted: servers detach when they stop);
//! - the wrappers `controlBoard_nws_yarp` (`name`, `period` in s), `controlboardwrapper2`
//!   (`name`, `period` in ms, `networks` ranges `first last device_first device_last`,
//!   `joints`), `controlboardremapper` (`axesNames`, or `networks` ranges and `joints`),
//!   `multipleanalogsensorsserver` and `analogServer` (`name`, `period`; the sensors by ours
//!   `ft` / `imu`, since the simulated robot is one device with all of them) and `inertial`;
//! - every other type is one of our drivers (`sim_icub`, `fake_motion_control`, ...), its
//!   parameters the driver's; a `<group name="serve">` in a served device holds the server's
//!   own settings (`clock`, `safety`, ...: [`devices::nws::HostConfig`]);
//! - `${portprefix}` and `${name}` in attribute values and texts.
//!
//! Values are YARP's text: numbers, `true`/`false`, strings, lists in parentheses.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::config::{DeviceEntry, InterfaceConfig, InterfaceError, NetworkConfig};
use quick_xml::events::Event;
use quick_xml::Reader;

/// One element of a file, with where it is.
#[derive(Clone, Debug)]
struct Element {
    name: String,
    attrs: Vec<(String, String)>,
    children: Vec<Element>,
    text: String,
    file: PathBuf,
    line: usize,
}

impl Element {
    fn attr(&self, k: &str) -> Option<&str> {
        self.attrs.iter().find(|(a, _)| a == k).map(|(_, v)| v.as_str())
    }

    fn need(&self, k: &str) -> Result<&str, InterfaceError> {
        self.attr(k).ok_or_else(|| self.error(format!("needs a {k}=\"...\" attribute")))
    }

    fn error(&self, msg: impl std::fmt::Display) -> InterfaceError {
        InterfaceError::Config(format!("{}:{}: <{}>: {msg}", self.file.display(), self.line, self.name))
    }

    fn only_attrs(&self, allowed: &[&str]) -> Result<(), InterfaceError> {
        match self.attrs.iter().find(|(k, _)| !allowed.contains(&k.as_str())) {
            Some((k, _)) => Err(self.error(format!("unknown attribute {k:?} (known: {})", allowed.join(", ")))),
            None => Ok(()),
        }
    }
}

fn line_of(text: &str, pos: usize) -> usize {
    text.as_bytes()[..pos.min(text.len())].iter().filter(|&&b| b == b'\n').count() + 1
}

/// Parses one file into its root element.
fn parse_file(path: &Path) -> Result<Element, InterfaceError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| InterfaceError::Read { path: path.display().to_string(), source })?;
    let mut r = Reader::from_str(&text);
    let mut stack: Vec<Element> = Vec::new();
    let mut root = None;
    let err =
        |pos: usize, msg: String| InterfaceError::Config(format!("{}:{}: {msg}", path.display(), line_of(&text, pos)));
    loop {
        let pos = r.buffer_position() as usize;
        let ev = r.read_event().map_err(|e| err(pos, format!("not well-formed XML: {e}")))?;
        match ev {
            Event::Start(ref e) | Event::Empty(ref e) => {
                let mut attrs = Vec::new();
                for a in e.attributes() {
                    let a = a.map_err(|e| err(pos, format!("bad attribute: {e}")))?;
                    let raw = String::from_utf8_lossy(&a.value).into_owned();
                    let v = quick_xml::escape::unescape(&raw).map(|c| c.into_owned()).unwrap_or(raw);
                    attrs.push((String::from_utf8_lossy(a.key.as_ref()).into_owned(), v));
                }
                let el = Element {
                    name: String::from_utf8_lossy(e.name().as_ref()).into_owned(),
                    attrs,
                    children: Vec::new(),
                    text: String::new(),
                    file: path.to_path_buf(),
                    line: line_of(&text, pos),
                };
                if matches!(ev, Event::Start(_)) {
                    stack.push(el);
                } else {
                    match stack.last_mut() {
                        Some(p) => p.children.push(el),
                        None => root = Some(el),
                    }
                }
            }
            Event::Text(t) => {
                if let Some(p) = stack.last_mut() {
                    let raw = String::from_utf8_lossy(t.as_ref()).into_owned();
                    p.text.push_str(&quick_xml::escape::unescape(&raw).map(|c| c.into_owned()).unwrap_or(raw));
                }
            }
            Event::CData(t) => {
                if let Some(p) = stack.last_mut() {
                    p.text.push_str(&String::from_utf8_lossy(t.as_ref()));
                }
            }
            Event::End(_) => {
                let el = stack.pop().ok_or_else(|| err(pos, "a closing tag with no opening one".into()))?;
                match stack.last_mut() {
                    Some(p) => p.children.push(el),
                    None => root = Some(el),
                }
            }
            Event::Eof => break,
            _ => {}
        }
    }
    if let Some(open) = stack.last() {
        return Err(open.error("is never closed"));
    }
    root.ok_or_else(|| InterfaceError::Config(format!("{}: no root element", path.display())))
}

/// Substitutes `${portprefix}` and `${name}`; any other `${...}` is an error.
fn substitute(el: &Element, s: &str, vars: &BTreeMap<&str, String>) -> Result<String, InterfaceError> {
    let mut out = String::new();
    let mut rest = s;
    while let Some(i) = rest.find("${") {
        out.push_str(&rest[..i]);
        let j = rest[i..].find('}').ok_or_else(|| el.error(format!("unclosed ${{ in {s:?}")))? + i;
        let key = &rest[i + 2..j];
        let v =
            vars.get(key).ok_or_else(|| el.error(format!("unknown variable ${{{key}}} (known: portprefix, name)")))?;
        out.push_str(v);
        rest = &rest[j + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

/// A YARP text value as TOML: integers, floats, `true`/`false`, strings (quoted or bare) and
/// lists in parentheses, as YARP's `Bottle::fromString` reads them.
fn parse_values(text: &str) -> Result<Vec<toml::Value>, String> {
    fn atom(w: &str) -> toml::Value {
        if let Ok(i) = w.parse::<i64>() {
            toml::Value::Integer(i)
        } else if let Ok(f) = w.parse::<f64>() {
            toml::Value::Float(f)
        } else {
            match w {
                "true" => toml::Value::Boolean(true),
                "false" => toml::Value::Boolean(false),
                _ => toml::Value::String(w.to_string()),
            }
        }
    }
    let mut stack: Vec<Vec<toml::Value>> = vec![Vec::new()];
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            c if c.is_whitespace() => {}
            '(' => stack.push(Vec::new()),
            ')' => {
                let list = stack.pop().filter(|_| !stack.is_empty()).ok_or("a ')' closes no list")?;
                stack.last_mut().expect("the outer list").push(toml::Value::Array(list));
            }
            '"' => {
                let mut s = String::new();
                loop {
                    match chars.next() {
                        Some('"') => break,
                        Some('\\') => s.push(chars.next().ok_or("a string ends in a backslash")?),
                        Some(c) => s.push(c),
                        None => return Err("an unclosed string".into()),
                    }
                }
                stack.last_mut().expect("a list").push(toml::Value::String(s));
            }
            c => {
                let mut w = c.to_string();
                while let Some(&n) = chars.peek() {
                    if n.is_whitespace() || n == '(' || n == ')' {
                        break;
                    }
                    w.push(n);
                    chars.next();
                }
                stack.last_mut().expect("a list").push(atom(&w));
            }
        }
    }
    match stack.pop() {
        Some(top) if stack.is_empty() => Ok(top),
        _ => Err("an unclosed list".into()),
    }
}

/// A `<param>`'s text as one value (a single item, or a list of several).
fn param_value(el: &Element, text: &str) -> Result<toml::Value, InterfaceError> {
    let mut v = parse_values(text).map_err(|e| el.error(format!("value {text:?}: {e}")))?;
    Ok(match v.len() {
        0 => toml::Value::String(String::new()),
        1 => v.remove(0),
        _ => toml::Value::Array(v),
    })
}

/// One `<device>` read: its params (groups as tables, paramlists as tables of elems) and its
/// attach networks.
struct DeviceXml {
    el: Element,
    name: String,
    kind: String,
    params: toml::Table,
    attach: Vec<(String, String)>,
}

fn read_params(
    el: &Element,
    vars: &BTreeMap<&str, String>,
    into: &mut toml::Table,
    attach: Option<&mut Vec<(String, String)>>,
) -> Result<(), InterfaceError> {
    let mut attach = attach;
    for c in &el.children {
        match c.name.as_str() {
            "param" => {
                c.only_attrs(&["name"])?;
                let text = substitute(c, &c.text, vars)?;
                into.insert(c.need("name")?.to_string(), param_value(c, &text)?);
            }
            "group" => {
                c.only_attrs(&["name"])?;
                let mut t = toml::Table::new();
                read_params(c, vars, &mut t, None)?;
                into.insert(c.need("name")?.to_string(), toml::Value::Table(t));
            }
            "paramlist" => {
                c.only_attrs(&["name"])?;
                let mut t = toml::Table::new();
                for e in &c.children {
                    if e.name != "elem" {
                        return Err(e.error("a <paramlist> holds <elem name=\"...\"> only"));
                    }
                    e.only_attrs(&["name"])?;
                    let text = substitute(e, &e.text, vars)?;
                    t.insert(e.need("name")?.to_string(), param_value(e, &text)?);
                }
                into.insert(c.need("name")?.to_string(), toml::Value::Table(t));
            }
            "action" => {
                c.only_attrs(&["phase", "level", "type"])?;
                match (c.need("phase")?, c.need("type")?) {
                    ("startup", "attach") => {
                        let Some(a) = attach.as_deref_mut() else {
                            return Err(c.error("an action belongs to a <device>"));
                        };
                        for p in &c.children {
                            if p.name != "paramlist" || p.attr("name") != Some("networks") {
                                return Err(p.error("an attach names its devices in <paramlist name=\"networks\">"));
                            }
                            for e in &p.children {
                                e.only_attrs(&["name"])?;
                                a.push((e.need("name")?.to_string(), substitute(e, e.text.trim(), vars)?));
                            }
                        }
                    }
                    ("shutdown", "detach") => {}
                    (phase, kind) => {
                        return Err(c.error(format!(
                            "action {kind:?} at {phase:?} is not supported (startup attach and shutdown detach are)"
                        )))
                    }
                }
            }
            other => return Err(c.error(format!("unknown element in <{}>: <{other}>", el.name))),
        }
    }
    Ok(())
}

/// The devices of `el` (a `<devices>` or `<device>`, or an include), in order.
fn collect_devices(
    el: &Element,
    vars: &BTreeMap<&str, String>,
    out: &mut Vec<DeviceXml>,
    including: &mut Vec<PathBuf>,
) -> Result<(), InterfaceError> {
    // An include reads its file and what it includes, refusing a file that is already being
    // read (a cycle would otherwise be read again at every level, without bound).
    let mut include = |href: &str, out: &mut Vec<DeviceXml>| -> Result<(), InterfaceError> {
        let base = el.file.parent().unwrap_or(Path::new("."));
        let path = base.join(substitute(el, href, vars)?);
        let key = std::fs::canonicalize(&path).unwrap_or_else(|_| path.clone());
        if including.contains(&key) {
            return Err(el.error(format!("{} includes itself (through {} files)", path.display(), including.len())));
        }
        if including.len() >= 16 {
            return Err(el.error("includes nest more than 16 deep"));
        }
        let root = parse_file(&path)?;
        including.push(key);
        let r = collect_devices(&root, vars, out, including);
        including.pop();
        r
    };
    match el.name.as_str() {
        "devices" => {
            el.only_attrs(&["file", "xmlns:xi"])?;
            if let Some(f) = el.attr("file") {
                include(f, out)?;
            }
            for c in &el.children {
                collect_devices(c, vars, out, including)?;
            }
        }
        "xi:include" => {
            el.only_attrs(&["href", "xmlns:xi"])?;
            include(el.need("href")?, out)?;
        }
        "device" => {
            el.only_attrs(&["name", "type", "xmlns:xi"])?;
            let mut d = DeviceXml {
                el: el.clone(),
                name: el.need("name")?.to_string(),
                kind: el.need("type")?.to_string(),
                params: toml::Table::new(),
                attach: Vec::new(),
            };
            read_params(el, vars, &mut d.params, Some(&mut d.attach))?;
            out.push(d);
        }
        other => return Err(el.error(format!("expected <devices>, <device> or <xi:include>, found <{other}>"))),
    }
    Ok(())
}

/// Lists a driver's axes from its type and parameters.
pub type AxisNames<'a> = dyn Fn(&str, &toml::Table) -> Result<Vec<String>, InterfaceError> + 'a;

/// Per motion device: its parts, its sensor servers, its wrappers' periods (s).
type Served = (Vec<toml::Value>, Vec<toml::Value>, Vec<f64>);

const WRAPPERS: &[&str] =
    &["controlBoard_nws_yarp", "controlboardwrapper2", "multipleanalogsensorsserver", "analogServer", "inertial"];

/// Reads a robot file (and what it includes) into the configuration the TOML would give.
/// `axis_names(driver, params)` lists a motion device's axes, for wrappers that select them
/// by index.
pub fn load(path: &Path, axis_names: &AxisNames<'_>) -> Result<InterfaceConfig, InterfaceError> {
    // A device is made once to list its axes, without its server settings.
    let cache: std::cell::RefCell<BTreeMap<String, Vec<String>>> = Default::default();
    let names_of = |kind: &str, params: &toml::Table| -> Result<Vec<String>, InterfaceError> {
        let key = format!("{kind} {params}");
        if let Some(n) = cache.borrow().get(&key) {
            return Ok(n.clone());
        }
        let mut p = params.clone();
        p.remove("serve");
        let n = axis_names(kind, &p)?;
        cache.borrow_mut().insert(key, n.clone());
        Ok(n)
    };
    let axis_names = &names_of;
    let root = parse_file(path)?;
    let mut including = vec![std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf())];
    if root.name != "robot" {
        return Err(root.error("a robot file's root is <robot name=\"...\">"));
    }
    root.only_attrs(&["name", "portprefix", "build", "xmlns:xi"])?;
    let name = root.need("name")?.to_string();
    let prefix = root.attr("portprefix").unwrap_or(&name).trim_matches('/').to_string();
    let vars: BTreeMap<&str, String> = [("portprefix", prefix.clone()), ("name", name.clone())].into();
    let mut network = NetworkConfig::default();
    let mut found = Vec::new();
    for c in &root.children {
        match c.name.as_str() {
            "params" => {
                let mut t = toml::Table::new();
                read_params(c, &vars, &mut t, None)?;
                network = toml::Value::Table(t).try_into().map_err(|e| c.error(format!("robot params: {e}")))?;
            }
            "devices" | "device" | "xi:include" => collect_devices(c, &vars, &mut found, &mut including)?,
            other => return Err(c.error(format!("unknown element in <robot>: <{other}>"))),
        }
    }
    let by_name: BTreeMap<&str, &DeviceXml> = found.iter().map(|d| (d.name.as_str(), d)).collect();
    if by_name.len() != found.len() {
        return Err(root.error("two devices have the same name"));
    }
    // Motion devices: ours (not wrappers, not remappers). Their served parts and sensors.
    let mut serve: BTreeMap<String, Served> = BTreeMap::new();
    let mut robot: Option<String> = None;
    let motion = |d: &DeviceXml| !WRAPPERS.contains(&d.kind.as_str()) && d.kind != "controlboardremapper";
    // The axes a device provides: a motion device its own (by index, to names), a remapper
    // those it selects; with the motion device they come from.
    let provides = |dname: &str, at: &Element| -> Result<(String, Vec<String>), InterfaceError> {
        let d =
            by_name.get(dname).ok_or_else(|| at.error(format!("attaches to {dname:?}, which is no device here")))?;
        if motion(d) {
            return Ok((d.name.clone(), axis_names(&d.kind, &d.params)?));
        }
        if d.kind != "controlboardremapper" {
            return Err(at.error(format!("attaches to {dname:?}, a {} (a control board is needed)", d.kind)));
        }
        let mut source = None;
        let names: Vec<String>;
        if let Some(toml::Value::Array(a)) = d.params.get("axesNames") {
            for (net, target) in &d.attach {
                let t = by_name.get(target.as_str()).ok_or_else(|| {
                    d.el.error(format!("network {net} attaches to {target:?}, which is no device here"))
                })?;
                if !motion(t) {
                    return Err(d
                        .el
                        .error(format!("a remapper attaches to motion devices; {target:?} is a {}", t.kind)));
                }
                source.get_or_insert_with(|| t.name.clone());
            }
            names = a
                .iter()
                .map(|x| x.as_str().map(str::to_string).ok_or_else(|| d.el.error("axesNames are names")))
                .collect::<Result<_, _>>()?;
        } else {
            let (s, n) = ranges(d, &by_name, axis_names)?;
            source = Some(s);
            names = n;
        }
        let source = source.ok_or_else(|| d.el.error("attaches to no motion device"))?;
        Ok((source, names))
    };
    let mut devices = Vec::new();
    for d in &found {
        match d.kind.as_str() {
            "controlBoard_nws_yarp" | "controlboardwrapper2" => {
                let port = param_str(d, "name")?;
                let (rob, part) = split_port(&d.el, &port)?;
                check_robot(&d.el, &mut robot, &rob)?;
                let (source, names) = if d.kind == "controlboardwrapper2" && d.params.contains_key("networks") {
                    ranges(d, &by_name, axis_names)?
                } else {
                    let [(_, target)] = &d.attach[..] else {
                        return Err(d
                            .el
                            .error("attaches to exactly one device (<action phase=\"startup\" type=\"attach\">)"));
                    };
                    provides(target, &d.el)?
                };
                let spec: toml::Table = [
                    ("name".to_string(), toml::Value::String(part)),
                    ("axes".to_string(), toml::Value::Array(names.into_iter().map(toml::Value::String).collect())),
                ]
                .into_iter()
                .collect();
                let e = serve.entry(source).or_default();
                e.0.push(toml::Value::Table(spec));
                // The publication period: seconds for controlBoard_nws_yarp, ms for
                // controlboardwrapper2 (as YARP takes them).
                if let Some(p) = d.params.get("period").and_then(|v| v.as_float().or(v.as_integer().map(|i| i as f64)))
                {
                    e.2.push(if d.kind == "controlboardwrapper2" { p / 1000.0 } else { p });
                }
            }
            "multipleanalogsensorsserver" | "analogServer" | "inertial" => {
                let port = param_str(d, "name")?;
                let [(_, target)] = &d.attach[..] else {
                    return Err(d
                        .el
                        .error("attaches to exactly one device (<action phase=\"startup\" type=\"attach\">)"));
                };
                let t = by_name
                    .get(target.as_str())
                    .filter(|t| motion(t))
                    .ok_or_else(|| d.el.error(format!("attaches to {target:?}, which is no sensor device here")))?;
                // An analogServer with a `baseLink` (ours, after gazebo's `gazebo_basestate`
                // driver parameter) publishes the simulation's floating-base state.
                let base_link = d.params.get("baseLink").map(|v| v.as_str().map(str::to_string));
                let kind = match (d.kind.as_str(), &base_link) {
                    ("multipleanalogsensorsserver", None) => "multiple_analog",
                    ("analogServer", None) => "analog",
                    ("analogServer", Some(_)) => "base_state",
                    ("inertial", None) => "inertial",
                    (k, _) => return Err(d.el.error(format!("baseLink is a parameter of analogServer, not of {k}"))),
                };
                let mut spec = toml::Table::new();
                spec.insert("kind".into(), toml::Value::String(kind.into()));
                spec.insert("name".into(), toml::Value::String(port));
                if let Some(link) = base_link {
                    let link = link.ok_or_else(|| d.el.error("baseLink names a link"))?;
                    spec.insert("base_link".into(), toml::Value::String(link));
                }
                for k in ["ft", "imu"] {
                    if let Some(v) = d.params.get(k) {
                        let list = match v {
                            toml::Value::Array(_) => v.clone(),
                            x => toml::Value::Array(vec![x.clone()]),
                        };
                        spec.insert(k.into(), list);
                    }
                }
                for k in d.params.keys() {
                    if !["name", "period", "ft", "imu", "deviceId", "baseLink"].contains(&k.as_str()) {
                        return Err(d.el.error(format!(
                            "unknown parameter {k:?} of {} (known: name, period, ft, imu, baseLink)",
                            d.kind
                        )));
                    }
                }
                serve.entry(t.name.clone()).or_default().1.push(toml::Value::Table(spec));
            }
            "controlboardremapper" => {
                let nets: Vec<String> = match d.params.get("networks") {
                    Some(toml::Value::Array(a)) => a.iter().filter_map(|x| x.as_str().map(str::to_string)).collect(),
                    Some(toml::Value::Table(t)) => t.keys().cloned().collect(),
                    _ => Vec::new(),
                };
                if let Some(k) = d
                    .params
                    .keys()
                    .find(|k| !["axesNames", "networks", "joints"].contains(&k.as_str()) && !nets.contains(k))
                {
                    return Err(d.el.error(format!(
                        "unknown parameter {k:?} of controlboardremapper (known: axesNames, networks, joints, and one range per network)"
                    )));
                }
            }
            _ => {}
        }
        if WRAPPERS.contains(&d.kind.as_str()) {
            let known: &[&str] = match d.kind.as_str() {
                "controlBoard_nws_yarp" => &["name", "period"],
                "controlboardwrapper2" => &["name", "period", "networks", "joints"],
                _ => &["name", "period", "ft", "imu", "deviceId", "baseLink"],
            };
            if let Some(k) = d.params.keys().find(|k| {
                !known.contains(&k.as_str())
                    && !d.params.get("networks").and_then(|n| n.as_table()).is_some_and(|n| n.contains_key(*k))
            }) {
                return Err(d.el.error(format!("unknown parameter {k:?} of {} (known: {})", d.kind, known.join(", "))));
            }
        }
    }
    for d in &found {
        if !motion(d) {
            continue;
        }
        let mut params = d.params.clone();
        let mut serve_table = match params.remove("serve") {
            Some(toml::Value::Table(t)) => Some(t),
            Some(_) => return Err(d.el.error("<group name=\"serve\"> holds the server's settings")),
            None => None,
        };
        let entry = serve.remove(&d.name);
        let host = match (entry, serve_table.take()) {
            (None, None) => None,
            (None, Some(_)) => {
                return Err(d.el.error("has server settings (<group name=\"serve\">) but no wrapper attaches to it"))
            }
            (Some((parts, sensors, periods)), t) => {
                let mut t = t.unwrap_or_default();
                if let Some(&p) = periods.first() {
                    if periods.iter().any(|&q| (q - p).abs() > 1e-12) {
                        return Err(d.el.error(format!(
                            "its wrappers publish at different periods {periods:?} s: one host publishes at one"
                        )));
                    }
                    t.entry("period").or_insert(toml::Value::Float(p));
                }
                t.insert("robot".into(), toml::Value::String(robot.clone().unwrap_or_else(|| prefix.clone())));
                t.insert("parts".into(), toml::Value::Array(parts));
                if !sensors.is_empty() {
                    t.insert("sensors".into(), toml::Value::Array(sensors));
                }
                Some(toml::Value::Table(t).try_into().map_err(|e| d.el.error(format!("serving: {e}")))?)
            }
        };
        devices.push(DeviceEntry { name: d.name.clone(), driver: d.kind.clone(), params, serve: host });
    }
    if devices.is_empty() {
        return Err(root.error("starts no device"));
    }
    let cfg = InterfaceConfig { network, devices };
    cfg.check()?;
    Ok(cfg)
}

/// A wrapper's or remapper's `networks` ranges (`first last device_first device_last` per
/// network, as controlboardwrapper2 and controlboardremapper take them), with `joints`
/// axes in all, resolved to axis names through the attach action.
fn ranges(
    d: &DeviceXml,
    by_name: &BTreeMap<&str, &DeviceXml>,
    axis_names: &AxisNames<'_>,
) -> Result<(String, Vec<String>), InterfaceError> {
    let nets = match d.params.get("networks") {
        Some(toml::Value::Table(t)) => t.clone(),
        Some(toml::Value::Array(a)) => {
            // controlboardremapper: `networks (a b)` with a paramlist or param per network.
            let mut t = toml::Table::new();
            for n in a {
                let n = n.as_str().ok_or_else(|| d.el.error("networks are names"))?;
                let r = d.params.get(n).ok_or_else(|| d.el.error(format!("network {n} has no range")))?;
                t.insert(n.into(), r.clone());
            }
            t
        }
        _ => return Err(d.el.error("needs its axes: axesNames, or networks with their ranges")),
    };
    let joints = d
        .params
        .get("joints")
        .and_then(toml::Value::as_integer)
        .ok_or_else(|| d.el.error("networks need joints = the axes in all"))?;
    let mut names: Vec<Option<String>> =
        vec![None; usize::try_from(joints).map_err(|_| d.el.error("joints must be positive"))?];
    let mut source: Option<String> = None;
    for (net, range) in &nets {
        let r: Vec<i64> = match range {
            toml::Value::Array(a) => a.iter().filter_map(toml::Value::as_integer).collect(),
            _ => vec![],
        };
        let [w0, w1, d0, d1] = r[..] else {
            return Err(d
                .el
                .error(format!("network {net}: a range is four integers, first last device_first device_last")));
        };
        let target = d
            .attach
            .iter()
            .find(|(n, _)| n == net)
            .map(|(_, t)| t)
            .ok_or_else(|| d.el.error(format!("network {net} is attached to no device")))?;
        let t = by_name
            .get(target.as_str())
            .ok_or_else(|| d.el.error(format!("network {net} attaches to {target:?}, which is no device here")))?;
        if source.as_ref().is_some_and(|s| s != &t.name) {
            return Err(d.el.error("its networks attach to more than one motion device (one is served per host)"));
        }
        source = Some(t.name.clone());
        let all = axis_names(&t.kind, &t.params)?;
        if w1 - w0 != d1 - d0 || w0 < 0 || d0 < 0 || w1 < w0 {
            return Err(d.el.error(format!("network {net}: {w0}..{w1} and {d0}..{d1} are not ranges of one length")));
        }
        for k in 0..=(w1 - w0) {
            let (w, a) = ((w0 + k) as usize, (d0 + k) as usize);
            let slot = names
                .get_mut(w)
                .ok_or_else(|| d.el.error(format!("network {net}: axis {w} is past joints = {joints}")))?;
            let name = all
                .get(a)
                .ok_or_else(|| d.el.error(format!("network {net}: {target} has no axis {a} (it has {})", all.len())))?;
            *slot = Some(name.clone());
        }
    }
    let names = names
        .into_iter()
        .enumerate()
        .map(|(i, n)| n.ok_or_else(|| d.el.error(format!("axis {i} of {joints} is in no network"))))
        .collect::<Result<_, _>>()?;
    Ok((source.ok_or_else(|| d.el.error("has no networks"))?, names))
}

fn param_str(d: &DeviceXml, k: &str) -> Result<String, InterfaceError> {
    match d.params.get(k) {
        Some(toml::Value::String(s)) => Ok(s.clone()),
        _ => Err(d.el.error(format!("needs <param name=\"{k}\"> (its port name)"))),
    }
}

/// `/icubSim/left_leg` → (`icubSim`, `left_leg`).
fn split_port(el: &Element, port: &str) -> Result<(String, String), InterfaceError> {
    let p = port.trim_matches('/');
    match p.split_once('/') {
        Some((r, part)) if !r.is_empty() && !part.is_empty() && !part.contains('/') => Ok((r.into(), part.into())),
        _ => Err(el.error(format!("a control board's name is /<robot>/<part>, not {port:?}"))),
    }
}

fn check_robot(el: &Element, robot: &mut Option<String>, r: &str) -> Result<(), InterfaceError> {
    match robot {
        Some(x) if x != r => Err(el.error(format!("serves under /{r}, another robot than /{x}: one prefix per file"))),
        _ => {
            *robot = Some(r.to_string());
            Ok(())
        }
    }
}
