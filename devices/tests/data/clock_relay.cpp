#include <cstdio>
#include <csignal>
#include <atomic>
#include <yarp/os/Network.h>
#include <yarp/os/Port.h>
#include <yarp/os/RpcClient.h>
#include <yarp/os/Time.h>
#include <GazeboYarpPlugins/ClockServer.h>

// A real thrift ClockServer server, without our stepWithCommands: it relays every call to
// the ClockServer at argv[2], as a clock of another simulator would serve its own.
class Relay : public GazeboYarpPlugins::ClockServer {
public:
    GazeboYarpPlugins::ClockServer to;
    void pauseSimulation() override { to.pauseSimulation(); }
    void continueSimulation() override { to.continueSimulation(); }
    void stepSimulation(const std::int32_t n) override { to.stepSimulation(n); }
    void stepSimulationAndWait(const std::int32_t n) override { to.stepSimulationAndWait(n); }
    void resetSimulationTime() override { to.resetSimulationTime(); }
    double getSimulationTime() override { return to.getSimulationTime(); }
    double getStepSize() override { return to.getStepSize(); }
    void resetSimulation() override { to.resetSimulation(); }
};

static std::atomic<bool> stop{false};
static void on_term(int) { stop = true; }

int main(int argc, char** argv) {
    if (argc != 3) return 1;
    std::signal(SIGTERM, on_term);
    std::signal(SIGINT, on_term);
    yarp::os::Network yarp;
    yarp::os::RpcClient out;
    if (!out.open(std::string(argv[1]) + "/relay:o")) return 2;
    if (!yarp::os::Network::connect(out.getName(), argv[2])) return 3;
    Relay relay;
    relay.to.yarp().attachAsClient(out);
    yarp::os::Port in;
    relay.yarp().attachAsServer(in);
    if (!in.open(argv[1])) return 4;
    std::printf("ready\n");
    std::fflush(stdout);
    while (!stop) yarp::os::Time::delay(0.05);
    in.close();
    out.close();
    return 0;
}
