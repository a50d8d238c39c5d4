//! [`RemoteSensors`]: F/T sensors and IMUs of any `multipleanalogsensorsserver` (ours or
//! real YARP's), as YARP's `multipleanalogsensorsclient` reads them: metadata once by
//! `getMetadata` on `<remote>/rpc:o`, measurements streamed from `<remote>/measures:o` to
//! `<local>/measures:i`. A measurement older than `timeout` (since it arrived; the real
//! client's default is 10 ms) is an error, not old data. Units: radians in our traits,
//! degrees on the wire.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use yarp_lite::{Bottle, Carrier, InputPolicy, Network, Port, RpcClient, Stamp, Value};

use crate::device::{Device, DeviceConfig};
use crate::error::{DeviceError, Result};
use crate::interfaces::*;
use crate::proto::sensors::{parse_metadata, Category, Metadata, SensorData, CATEGORIES};

use super::comm;

/// How to reach a sensor server.
#[derive(Clone, Debug, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteSensorParams {
    /// The server's prefix (`/icubSim/left_foot`).
    pub remote: String,
    /// Our ports' prefix.
    pub local: String,
    /// A measurement older than this (s, since arrival) is an error (default 0.01, as YARP's).
    #[serde(default = "default_timeout")]
    pub timeout: f64,
}

fn default_timeout() -> f64 {
    0.01
}

struct Cache {
    data: SensorData,
    stamp: Stamp,
    arrived: Option<Instant>,
}

/// A remote multiple-analog-sensors server.
pub struct RemoteSensors {
    net: Network,
    last_retry: Mutex<Option<Instant>>,
    remote: String,
    meta: [Vec<Metadata>; CATEGORIES],
    port: Port,
    cache: Mutex<Cache>,
    timeout: Duration,
    /// `<remote>/measures:o`.
    source: String,
    detached: bool,
    /// The stream's carrier.
    carrier: Carrier,
}

impl RemoteSensors {
    /// Connects, reads the metadata, and waits up to 2 s for the first measurement.
    pub fn connect(net: &Network, p: RemoteSensorParams) -> Result<RemoteSensors> {
        Self::connect_with(net, p, Carrier::Tcp)
    }

    /// [`RemoteSensors::connect`] with the stream sent over `carrier` (`fast_tcp`: no acks,
    /// for readers that only want the newest measurement).
    pub fn connect_with(net: &Network, p: RemoteSensorParams, carrier: Carrier) -> Result<RemoteSensors> {
        if !(p.timeout.is_finite() && p.timeout > 0.0) {
            return Err(DeviceError::Config(format!("timeout = {} must be positive", p.timeout)));
        }
        let remote = p.remote.trim_end_matches('/').to_string();
        let local = p.local.trim_end_matches('/').to_string();
        let mut rpc = RpcClient::connect_as(net, &format!("{remote}/rpc:o"), &format!("{local}/rpc:i"))
            .map_err(comm(&format!("{remote}/rpc:o")))?;
        let reply = rpc
            .call(&Bottle::plain_from_values(vec![Value::String("getMetadata".into())]))
            .map_err(comm("getMetadata"))?;
        let meta = parse_metadata(&reply).map_err(|e| DeviceError::Communication(format!("getMetadata: {e}")))?;
        let port = Port::builder(&format!("{local}/measures:i"))
            .network(net)
            .input(InputPolicy::Latest)
            .open_blocking()
            .map_err(comm("measures:i"))?;
        super::subscribe(net, &format!("{remote}/measures:o"), port.name(), carrier)?;
        let me = RemoteSensors {
            source: format!("{remote}/measures:o"),
            net: net.clone(),
            last_retry: Mutex::new(None),
            remote,
            meta,
            port,
            cache: Mutex::new(Cache { data: SensorData::default(), stamp: Stamp::NONE, arrived: None }),
            timeout: Duration::from_secs_f64(p.timeout),
            detached: false,
            carrier,
        };
        let t0 = Instant::now();
        while me.refresh(Some(Duration::from_millis(20)))?.arrived.is_none() {
            if t0.elapsed() > Duration::from_secs(2) {
                return Err(DeviceError::NotReady(format!("no measurement from {}", me.remote)));
            }
        }
        Ok(me)
    }

    fn refresh(&self, wait: Option<Duration>) -> Result<std::sync::MutexGuard<'_, Cache>> {
        let mut c = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        let mut m = self.port.try_read();
        if m.is_none() {
            if let Some(w) = wait {
                m = self.port.read_blocking(Some(w)).map_err(comm("measures:i"))?;
            }
        }
        if let Some(m) = m {
            self.take(&mut c, m.data(), m.stamp(), m.arrived)?;
        }
        Ok(c)
    }

    fn take(&self, c: &mut Cache, data: &[u8], stamp: Stamp, arrived: Instant) -> Result<()> {
        c.data.decode_from(data).map_err(|e| DeviceError::Communication(format!("measures: {e}")))?;
        for (k, (have, meta)) in c.data.categories.iter().zip(&self.meta).enumerate() {
            if have.len() != meta.len() {
                return Err(DeviceError::Communication(format!(
                    "category {k} has {} measurements and {} metadata entries",
                    have.len(),
                    meta.len()
                )));
            }
        }
        c.stamp = stamp;
        c.arrived = Some(arrived);
        Ok(())
    }

    /// The server's `measures:o`.
    pub fn state_source(&self) -> &str {
        &self.source
    }

    /// Takes a measurement that came another way than the stream (a `stepWithCommands`
    /// reply): the bytes as `measures:o` publishes them, and their stamp. It counts as
    /// arrived now.
    pub fn accept_measurement(&self, bytes: &[u8], stamp: Stamp) -> Result<()> {
        let mut c = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        self.take(&mut c, bytes, stamp, Instant::now())
    }

    /// Stops the stream (measurements then come only through
    /// [`RemoteSensors::accept_measurement`]), and does not ask for it again after an outage.
    pub fn detach_stream(&mut self) -> Result<()> {
        if self.detached {
            return Ok(());
        }
        self.detached = true;
        let (net, from, to) = (self.net.clone(), self.source.clone(), self.port.name().to_string());
        yarp_lite::runtime::block_on(async move { yarp_lite::port::disconnect(&net, &from, &to).await })
            .map_err(|e| DeviceError::Communication(e.to_string()))?
            .map_err(comm("disconnect measures:o"))?;
        while self.port.try_read().is_some() {}
        Ok(())
    }

    /// Takes the measurements from `port` instead of the server's `measures:o`: its monitor
    /// twin (`proto::status::monitor_port`), for a reader that shows the newest measurement.
    /// Subscribed at once unless the stream is detached.
    pub fn set_stream_source(&mut self, port: &str) -> Result<()> {
        let attached = !self.detached;
        self.detach_stream()?;
        self.source = port.to_string();
        if attached {
            self.attach_stream()?;
        }
        Ok(())
    }

    /// Subscribes to the stream again after [`RemoteSensors::detach_stream`].
    pub fn attach_stream(&mut self) -> Result<()> {
        if !self.detached {
            return Ok(());
        }
        self.detached = false;
        super::subscribe(&self.net, &self.source, self.port.name(), self.carrier)
    }

    /// After an outage, asks the server's stream again (a restarted server has new ports), at
    /// most every 250 ms.
    fn resubscribe(&self) {
        if self.detached {
            return;
        }
        let mut last = self.last_retry.lock().unwrap_or_else(|p| p.into_inner());
        if last.is_some_and(|t| t.elapsed() < Duration::from_millis(250)) {
            return;
        }
        *last = Some(Instant::now());
        // Best effort: what fails is tried again at the next stale read.
        let _ = super::subscribe(&self.net, &self.source, self.port.name(), self.carrier);
    }

    fn fresh(&self) -> Result<std::sync::MutexGuard<'_, Cache>> {
        let c = self.refresh(None)?;
        match c.arrived {
            Some(t) if t.elapsed() <= self.timeout => Ok(c),
            Some(t) if t.elapsed() > Duration::from_millis(250) => {
                drop(c);
                self.resubscribe();
                Err(DeviceError::Stale {
                    what: format!("{}/measures:o", self.remote),
                    age_ms: t.elapsed().as_secs_f64() * 1e3,
                    limit_ms: self.timeout.as_secs_f64() * 1e3,
                })
            }
            Some(t) => Err(DeviceError::Stale {
                what: format!("{}/measures:o", self.remote),
                age_ms: t.elapsed().as_secs_f64() * 1e3,
                limit_ms: self.timeout.as_secs_f64() * 1e3,
            }),
            None => Err(DeviceError::NotReady(format!("no measurement from {}", self.remote))),
        }
    }

    /// The sensors of one category, as the server describes them.
    pub fn metadata(&self, c: Category) -> &[Metadata] {
        &self.meta[c as usize]
    }

    /// The stamp of the newest message.
    pub fn stamp(&self) -> Result<Stamp> {
        Ok(self.fresh()?.stamp)
    }

    /// Waits until the newest message's stamp count is at least `count` (wrap-aware).
    pub fn wait_for_stamp(&self, count: i32, timeout: Duration) -> Result<Stamp> {
        let deadline = Instant::now() + timeout;
        loop {
            let now = Instant::now();
            let c = self.refresh(Some(deadline.saturating_duration_since(now).min(Duration::from_millis(50))))?;
            if c.stamp.is_valid() && c.stamp.count.wrapping_sub(count) >= 0 {
                return Ok(c.stamp);
            }
            if now >= deadline {
                return Err(DeviceError::NotReady(format!("{} never reached stamp {count}", self.remote)));
            }
        }
    }

    /// Waits until the newest message is stamped at simulated time `time` or later.
    pub fn wait_for_time(&self, time: f64, timeout: Duration) -> Result<Stamp> {
        let deadline = Instant::now() + timeout;
        loop {
            let now = Instant::now();
            let c = self.refresh(Some(deadline.saturating_duration_since(now).min(Duration::from_millis(50))))?;
            if c.stamp.is_valid() && c.stamp.time >= time {
                return Ok(c.stamp);
            }
            if now >= deadline {
                return Err(DeviceError::NotReady(format!("{} never reached time {time}", self.remote)));
            }
        }
    }

    /// The newest measurements, in wire units.
    pub fn data(&self) -> Result<(SensorData, Stamp)> {
        let c = self.fresh()?;
        Ok((c.data.clone(), c.stamp))
    }

    /// Closes the port.
    pub fn close(&self) -> Result<()> {
        self.port.close_blocking().map_err(comm("close"))
    }

    fn index(&self, c: Category, i: usize, what: &'static str) -> Result<usize> {
        let n = self.meta[c as usize].len();
        if i >= n {
            return Err(DeviceError::OutOfRange { what, index: i, count: n });
        }
        Ok(i)
    }
}

impl SixAxisForceTorqueSensors for RemoteSensors {
    fn ft_sensor_count(&self) -> usize {
        self.meta[Category::ForceTorque as usize].len()
    }
    fn ft_sensor_name(&self, sensor: usize) -> Result<&str> {
        let i = self.index(Category::ForceTorque, sensor, "F/T sensor")?;
        Ok(&self.meta[Category::ForceTorque as usize][i].name)
    }
    fn ft_sensor_frame(&self, sensor: usize) -> Result<&str> {
        let i = self.index(Category::ForceTorque, sensor, "F/T sensor")?;
        Ok(&self.meta[Category::ForceTorque as usize][i].frame)
    }
    fn ft_measure(&self, sensor: usize, out: &mut [f64; 6]) -> Result<Stamp> {
        let i = self.index(Category::ForceTorque, sensor, "F/T sensor")?;
        let c = self.fresh()?;
        let m = &c.data.categories[Category::ForceTorque as usize][i];
        if m.values.len() != 6 {
            return Err(DeviceError::Communication(format!("an F/T measurement has {} values", m.values.len())));
        }
        out.copy_from_slice(&m.values);
        Ok(Stamp::new(c.stamp.count, m.time))
    }
}

impl InertialSensors for RemoteSensors {
    fn imu_count(&self) -> usize {
        self.meta[Category::Gyroscopes as usize].len()
    }
    fn imu_name(&self, imu: usize) -> Result<&str> {
        let i = self.index(Category::Gyroscopes, imu, "IMU")?;
        Ok(&self.meta[Category::Gyroscopes as usize][i].name)
    }
    fn imu_frame(&self, imu: usize) -> Result<&str> {
        let i = self.index(Category::Gyroscopes, imu, "IMU")?;
        Ok(&self.meta[Category::Gyroscopes as usize][i].frame)
    }
    fn imu_measure(&self, imu: usize) -> Result<(ImuMeasure, Stamp)> {
        let i = self.index(Category::Gyroscopes, imu, "IMU")?;
        let c = self.fresh()?;
        let get = |cat: Category, scale: f64| -> Result<[f64; 3]> {
            let m = c.data.categories[cat as usize]
                .get(i)
                .filter(|m| m.values.len() == 3)
                .ok_or_else(|| DeviceError::Communication(format!("no 3-vector for IMU {i} in {cat:?}")))?;
            Ok([m.values[0] * scale, m.values[1] * scale, m.values[2] * scale])
        };
        let rad = std::f64::consts::PI / 180.0;
        let m = ImuMeasure {
            gyro: get(Category::Gyroscopes, rad)?,
            accel: get(Category::Accelerometers, 1.0)?,
            rpy: get(Category::Orientation, rad)?,
        };
        let t = c.data.categories[Category::Gyroscopes as usize][i].time;
        Ok((m, Stamp::new(c.stamp.count, t)))
    }
}

impl RemoteSensors {
    /// The registry factory of the `multipleanalogsensorsclient` driver.
    pub fn factory(c: &DeviceConfig) -> Result<Box<dyn Device>> {
        let (p, net) = super::factory_setup::<RemoteSensorParams>(c, "multipleanalogsensorsclient")?;
        Ok(Box::new(RemoteSensors::connect(&net, p)?))
    }
}

impl Device for RemoteSensors {
    fn driver(&self) -> &str {
        "multipleanalogsensorsclient"
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
    fn as_any_mut(&mut self) -> &mut dyn std::any::Any {
        self
    }
    fn ft_sensors(&self) -> Option<&dyn SixAxisForceTorqueSensors> {
        (self.ft_sensor_count() > 0).then_some(self as &dyn SixAxisForceTorqueSensors)
    }
    fn inertial_sensors(&self) -> Option<&dyn InertialSensors> {
        (self.imu_count() > 0).then_some(self as &dyn InertialSensors)
    }
}
