// The lockstep loop of `wbc bench-stack` over real YARP 3.5's stack: a remote_controlboard
// on /icubSim/all_joints and an RpcClient on /clock/rpc. Each tick: read the encoders of the
// tick stepped to (waiting until their stamp changes), stream position-direct references
// holding the initial posture, stepSimulationAndWait 1. Prints one JSON line with the
// ticks per second and the loop's median, the same fields as `wbc bench-stack --json`.
//
// Usage: yarp_stack TICKS   (finds the name server through yarp.conf, as every YARP tool)
#include <yarp/dev/IControlMode.h>
#include <yarp/dev/IEncodersTimed.h>
#include <yarp/dev/IPositionDirect.h>
#include <yarp/dev/PolyDriver.h>
#include <yarp/os/Bottle.h>
#include <yarp/os/Network.h>
#include <yarp/os/Property.h>
#include <yarp/os/RpcClient.h>
#include <yarp/dev/Drivers.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <thread>
#include <vector>

using Clock = std::chrono::steady_clock;

int main(int argc, char** argv) {
    int ticks = argc > 1 ? std::atoi(argv[1]) : 1000;
    yarp::os::Network net;
    if (!yarp::os::Network::checkNetwork(2.0)) {
        std::fprintf(stderr, "yarp_stack: no name server\n");
        return 1;
    }
    yarp::os::Property p;
    p.put("device", "remote_controlboard");
    p.put("remote", "/icubSim/all_joints");
    p.put("local", "/yarpstack/all_joints");
    yarp::dev::PolyDriver dd(p);
    yarp::dev::IEncodersTimed* enc = nullptr;
    yarp::dev::IPositionDirect* pd = nullptr;
    yarp::dev::IControlMode* cm = nullptr;
    if (!dd.isValid() || !dd.view(enc) || !dd.view(pd) || !dd.view(cm)) {
        std::fprintf(stderr, "yarp_stack: cannot open remote_controlboard on /icubSim/all_joints\n");
        return 1;
    }
    int n = 0;
    enc->getAxes(&n);
    yarp::os::RpcClient clock;
    if (!clock.open("/yarpstack/clock:o") || !yarp::os::Network::connect("/yarpstack/clock:o", "/clock/rpc")) {
        std::fprintf(stderr, "yarp_stack: cannot reach /clock/rpc\n");
        return 1;
    }
    auto step = [&]() {
        yarp::os::Bottle cmd, reply;
        cmd.addString("stepSimulationAndWait");
        cmd.addInt32(1);
        return clock.write(cmd, reply);
    };
    std::vector<double> q(n), q0(n), ts(n);
    // The state of the current tick (the stream starts a few milliseconds after the open).
    for (int k = 0; k < 400 && !enc->getEncodersTimed(q0.data(), ts.data()); ++k) {
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    std::vector<int> modes(n, VOCAB_CM_POSITION_DIRECT);
    cm->setControlModes(modes.data());
    step();
    double last = ts[0];
    std::vector<double> loop_us;
    loop_us.reserve(ticks);
    auto start = Clock::now();
    for (int k = 0; k < ticks; ++k) {
        auto t0 = Clock::now();
        // The stepped tick's state: its stamp is newer than the last one read.
        auto deadline = t0 + std::chrono::seconds(5);
        while (true) {
            if (enc->getEncodersTimed(q.data(), ts.data()) && ts[0] > last) {
                break;
            }
            if (Clock::now() > deadline) {
                std::fprintf(stderr, "yarp_stack: no new state in 5 s at tick %d\n", k);
                return 1;
            }
            std::this_thread::yield();
        }
        last = ts[0];
        pd->setPositions(q0.data());
        if (!step()) {
            std::fprintf(stderr, "yarp_stack: stepSimulationAndWait failed\n");
            return 1;
        }
        loop_us.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
    }
    double wall = std::chrono::duration<double>(Clock::now() - start).count();
    std::sort(loop_us.begin(), loop_us.end());
    std::printf("{\"stack\": \"real YARP 3.5 (remote_controlboard, RpcClient)\", \"ticks\": %d, \"ticks_per_second\": %.1f, \"loop_p50_us\": %.1f}\n",
                ticks, ticks / wall, loop_us[loop_us.size() / 2]);
    dd.close();
    clock.close();
    return 0;
}
