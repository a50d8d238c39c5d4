//! The client of a simulation's clock: gazebo-yarp-plugins' thrift `ClockServer` on
//! `/clock/rpc` (pause, continue, step, step and wait, the time, resets), which our hosts and
//! real Gazebo serve alike, and our one-round-trip `stepWithCommands` exchange on the same
//! port (`crate::proto::lockstep`), which only ours answer.

use std::time::Duration;

use yarp_lite::{Bottle, Network, RpcClient, Value};

use crate::error::{DeviceError, Result};
use crate::proto::clock::ClockRequest;
use crate::proto::lockstep::{self, Reply, ReplySpans};
use crate::proto::vocab;

use super::comm;

/// A connection to a clock server's RPC port.
pub struct RemoteClock {
    rpc: RpcClient,
    step_size: f64,
    name: String,
}

impl RemoteClock {
    /// Connects `local` to the clock's `clock_rpc` (e.g. `/clock/rpc`) and asks its step.
    pub fn connect(net: &Network, clock_rpc: &str, local: &str) -> Result<RemoteClock> {
        let mut rpc = RpcClient::connect_as(net, clock_rpc, local).map_err(comm(clock_rpc))?;
        // A step's reply comes after the server's tick (a few hundred µs of physics): looking
        // for it that long, yielding, saves the wake-up a sleeping read would need.
        rpc.set_reply_poll(Duration::from_millis(2));
        let mut c = RemoteClock { rpc, step_size: 0.0, name: clock_rpc.to_string() };
        let r = c.call(ClockRequest::GetStepSize)?;
        c.step_size = r
            .get(0)
            .and_then(Value::as_f64)
            .filter(|d| d.is_finite() && *d > 0.0)
            .ok_or_else(|| DeviceError::Communication(format!("{clock_rpc} getStepSize answered {r}")))?;
        Ok(c)
    }

    /// The simulation's step (s), as the server gave it when connecting.
    pub fn step_size(&self) -> f64 {
        self.step_size
    }

    /// The clock's port.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Pauses the simulation (`pauseSimulation`).
    pub fn pause(&mut self) -> Result<()> {
        self.call(ClockRequest::Pause).map(drop)
    }

    /// Lets the simulation run freely (`continueSimulation`).
    pub fn resume(&mut self) -> Result<()> {
        self.call(ClockRequest::Continue).map(drop)
    }

    /// Asks for `n` steps without waiting for them (`stepSimulation`).
    pub fn step(&mut self, n: u32) -> Result<()> {
        self.call(ClockRequest::Step(n)).map(drop)
    }

    /// Steps `n` times and returns once they are done (`stepSimulationAndWait`): the server
    /// has then written the n-th tick's state.
    pub fn step_and_wait(&mut self, n: u32) -> Result<()> {
        self.call(ClockRequest::StepAndWait(n)).map(drop)
    }

    /// The simulated time (s).
    pub fn time(&mut self) -> Result<f64> {
        let r = self.call(ClockRequest::GetTime)?;
        r.get(0)
            .and_then(Value::as_f64)
            .ok_or_else(|| DeviceError::Communication(format!("getSimulationTime answered {r}")))
    }

    /// Sets the simulated time back to zero (`resetSimulationTime`).
    pub fn reset_time(&mut self) -> Result<()> {
        self.call(ClockRequest::ResetTime).map(drop)
    }

    /// Puts the simulation back in its initial state (`resetSimulation`).
    pub fn reset(&mut self) -> Result<()> {
        self.call(ClockRequest::Reset).map(drop)
    }

    /// One `stepWithCommands` exchange (see `crate::proto::lockstep`): the encoded `request`
    /// (its commands applied at the first of its ticks), and the reply decoded into `spans`
    /// (ranges into `reply`). A server that refuses it (any other `ClockServer`) gives a
    /// [`DeviceError::Communication`] with its reason; [`RemoteClock::has_exchange`] asks
    /// first.
    pub fn exchange(&mut self, request: &[u8], reply: &mut Vec<u8>, spans: &mut ReplySpans) -> Result<()> {
        self.rpc.call_encoded(request, reply).map_err(comm("stepWithCommands"))?;
        match lockstep::decode_reply(reply, spans) {
            Ok(Reply::Done) => Ok(()),
            Ok(Reply::Refused(why)) => Err(DeviceError::Communication(format!("stepWithCommands: {why}"))),
            Err(e) => Err(DeviceError::Communication(format!("stepWithCommands: {e}"))),
        }
    }

    /// Whether the server answers `stepWithCommands` (an exchange of no ticks and no
    /// commands for the state ports `states`); on `Ok(true)`, `reply` and `spans` hold the
    /// current state of those ports.
    pub fn has_exchange<'a>(
        &mut self,
        states: impl ExactSizeIterator<Item = &'a str>,
        request: &mut Vec<u8>,
        reply: &mut Vec<u8>,
        spans: &mut ReplySpans,
    ) -> Result<bool> {
        lockstep::encode_request(request, 0, std::iter::empty(), states);
        match self.rpc.call_encoded(request, reply) {
            Ok(()) => {}
            // A server that does not know the method may send only the ack, or end the
            // connection (the client reconnects on its next call): both mean "not here".
            Err(yarp_lite::PortError::NoReply(_)) => {
                tracing::info!("{} has no stepWithCommands (it sent no reply)", self.name);
                return Ok(false);
            }
            Err(e) => return Err(comm("stepWithCommands")(e)),
        }
        match lockstep::decode_reply(reply, spans) {
            Ok(Reply::Done) => Ok(true),
            Ok(Reply::Refused(why)) => {
                tracing::info!("{} has no stepWithCommands ({why})", self.name);
                Ok(false)
            }
            Err(e) => Err(DeviceError::Communication(format!("stepWithCommands: {e}"))),
        }
    }

    fn call(&mut self, req: ClockRequest) -> Result<Bottle> {
        let reply = self.rpc.call(&req.to_bottle()).map_err(comm(&self.name))?;
        // A oneway call sent wanting a reply gets nothing (YARP shows it as [done]); a
        // refusal is [fail] "why".
        if reply.get(0).and_then(Value::as_vocab) == Some(vocab::FAIL) {
            return Err(DeviceError::Communication(format!("{} refused {req:?}: {reply}", self.name)));
        }
        Ok(reply)
    }
}
