// The loopback cases of `yarp-lite bench`, written against real YARP's C++ API, so that
// docs/benchmarks.md can put real YARP beside yarp-lite in the same run.
// Built and run by yarp-lite/benches/loopback.sh when a real YARP is installed
// (.ci/build-real-yarp.sh). Prints one JSON object with the keys of `yarp-lite bench --json`.
//
//   yarp_bench rpc|stream|blob CARRIER COUNT SIZE
//
// rpc: RpcClient -> Port with an echoing PortReader, SIZE float64 per request.
// stream: Port -> strict BufferedPort (a reading thread), SIZE float64 per message.
// blob: the same with one blob of SIZE bytes per message.

#include <yarp/os/Bottle.h>
#include <yarp/os/BufferedPort.h>
#include <yarp/os/ConnectionReader.h>
#include <yarp/os/ConnectionWriter.h>
#include <yarp/os/Network.h>
#include <yarp/os/Port.h>
#include <yarp/os/PortReader.h>
#include <yarp/os/RpcClient.h>
#include <yarp/os/Value.h>
#include <yarp/conf/version.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

using clk = std::chrono::steady_clock;

static double micros(clk::duration d) { return std::chrono::duration<double, std::micro>(d).count(); }

// Answers every request with the request itself.
class Echo : public yarp::os::PortReader {
public:
    bool read(yarp::os::ConnectionReader& c) override {
        yarp::os::Bottle b;
        if (!b.read(c)) {
            return false;
        }
        if (yarp::os::ConnectionWriter* w = c.getWriter()) {
            b.write(*w);
        }
        return true;
    }
};

static double percentile(std::vector<double> v, double q) {
    if (v.empty()) {
        return 0.0;
    }
    std::sort(v.begin(), v.end());
    return v[static_cast<size_t>(q * static_cast<double>(v.size() - 1))];
}

static void print(const std::string& mode, const std::string& carrier, int size, int count, double p50, double p99,
                  double rate, double bytes) {
    std::printf(
        "{\"mode\":\"%s\",\"carrier\":\"%s\",\"size\":%d,\"count\":%d,\"p50_us\":%.3f,\"p99_us\":%.3f,"
        "\"msgs_per_s\":%.1f,\"bytes_per_s\":%.1f,\"implementation\":\"YARP %s\"}\n",
        mode.c_str(), carrier.c_str(), size, count, p50, p99, rate, rate * bytes, YARP_VERSION);
}

int main(int argc, char** argv) {
    if (argc < 5) {
        std::fprintf(stderr, "usage: %s rpc|stream|blob CARRIER COUNT SIZE\n", argv[0]);
        return 2;
    }
    const std::string mode = argv[1];
    const std::string carrier = argv[2];
    const int count = std::atoi(argv[3]);
    const int size = std::atoi(argv[4]);
    yarp::os::Network yarp;
    if (!yarp::os::Network::checkNetwork(3.0)) {
        std::fprintf(stderr, "yarp_bench: no name server reachable\n");
        return 1;
    }
    yarp::os::Bottle msg;
    if (mode == "blob") {
        std::vector<char> data(static_cast<size_t>(size), 7);
        msg.add(yarp::os::Value(data.data(), size));
    } else {
        for (int i = 0; i < size; i++) {
            msg.addFloat64(i * 0.5);
        }
    }
    size_t encoded = 0;
    msg.toBinary(&encoded);
    const double bytes = static_cast<double>(encoded);

    if (mode == "rpc") {
        yarp::os::Port server;
        Echo echo;
        server.setReader(echo);
        server.open("/yarp_bench/rpc:s");
        yarp::os::RpcClient client;
        client.open("/yarp_bench/rpc:c");
        if (!yarp::os::Network::connect("/yarp_bench/rpc:c", "/yarp_bench/rpc:s", carrier)) {
            std::fprintf(stderr, "yarp_bench: connect failed\n");
            return 1;
        }
        yarp::os::Bottle reply;
        for (int i = 0; i < std::min(count, 2000); i++) {
            client.write(msg, reply);
        }
        std::vector<double> lat;
        lat.reserve(static_cast<size_t>(count));
        const auto t0 = clk::now();
        for (int i = 0; i < count; i++) {
            const auto t = clk::now();
            client.write(msg, reply);
            lat.push_back(micros(clk::now() - t));
        }
        const double total = micros(clk::now() - t0);
        print(mode, carrier, size, count, percentile(lat, 0.5), percentile(lat, 0.99), count / total * 1e6, bytes);
        client.close();
        server.close();
        return 0;
    }

    // Streams: a strict BufferedPort (it keeps every message, as yarp-lite's lossless queue
    // does) read by its own thread.
    yarp::os::BufferedPort<yarp::os::Bottle> in;
    in.setStrict(true);
    in.open("/yarp_bench/in");
    yarp::os::Port out;
    out.open("/yarp_bench/out");
    if (!yarp::os::Network::connect("/yarp_bench/out", "/yarp_bench/in", carrier)) {
        std::fprintf(stderr, "yarp_bench: connect failed\n");
        return 1;
    }
    const int warm = std::min(count, 1000);
    const int total_msgs = warm + count;
    clk::time_point t_first;
    clk::time_point t_last;
    std::thread reader([&] {
        for (int n = 1; n <= total_msgs; n++) {
            if (in.read(true) == nullptr) {
                break;
            }
            t_last = clk::now();
            if (n == warm) {
                t_first = t_last;
            }
        }
    });
    for (int i = 0; i < total_msgs; i++) {
        out.write(msg);
    }
    reader.join();
    const double total = micros(t_last - t_first);
    print(mode == "blob" ? "stream_blob" : mode, carrier, size, count, 0.0, 0.0, count / total * 1e6, bytes);
    out.close();
    in.close();
    return 0;
}
