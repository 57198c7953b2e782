// A hostile peer built against eProsima Fast DDS (the DDS of the Micro XRCE-DDS Agent):
// writes bytes that are not samples under PX4's in-topic type names
// (tests/test_dds_fastdds_interop.py builds and runs it).
//
//   fastdds_flood DOMAIN MEGABYTES SECONDS SEED TOPIC=TYPE=SIZE [TOPIC=TYPE=SIZE ...]
//
// For each TOPIC (e.g. rt/fmu/in/actuator_motors) a writer of a raw type registered under
// TYPE (e.g. px4_msgs::msg::dds_::ActuatorMotors_) with no type information, so a Cyclone
// reader of the real type matches it by name, as it matches the agent's writers. Once every
// writer has matched a reader (at most 30 s), it spreads MEGABYTES over SECONDS, round robin
// over the topics, alternating two kinds of sample:
//   garbage       1-2000 random bytes whose first byte is not 0 (no valid encapsulation);
//   wrong layout  an XCDR1 little-endian header and 0-400 random bytes, more than 3 bytes
//                 away from SIZE (the true XCDR1 size of TYPE), so that no end padding can
//                 make them look like a sample of TYPE.
// Prints "flood matched=1 garbage=N wrong_layout=M bytes=B" and exits 0, or "flood matched=0".
// Loopback only (UDPv4 on 127.0.0.1, initial peer 127.0.0.1).
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/topic/TopicDataType.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <thread>
#include <vector>

using namespace eprosima::fastdds::dds;
using eprosima::fastrtps::rtps::InstanceHandle_t;
using eprosima::fastrtps::rtps::SerializedPayload_t;

namespace {

constexpr uint32_t kMaxBytes = 4096;

// A sample is whatever bytes it holds, encapsulation included: serialize copies them as they are.
class RawType : public TopicDataType {
public:
    explicit RawType(const std::string& name)
    {
        setName(name.c_str());
        m_typeSize = kMaxBytes;
        m_isGetKeyDefined = false;
        auto_fill_type_object(false);
        auto_fill_type_information(false);
    }
    bool serialize(void* data, SerializedPayload_t* payload) override
    {
        auto* bytes = static_cast<std::vector<uint8_t>*>(data);
        std::memcpy(payload->data, bytes->data(), bytes->size());
        payload->length = static_cast<uint32_t>(bytes->size());
        return true;
    }
    bool deserialize(SerializedPayload_t*, void*) override { return false; }
    std::function<uint32_t()> getSerializedSizeProvider(void* data) override
    {
        auto* bytes = static_cast<std::vector<uint8_t>*>(data);
        return [bytes]() { return static_cast<uint32_t>(bytes->size()); };
    }
    void* createData() override { return new std::vector<uint8_t>(); }
    void deleteData(void* data) override { delete static_cast<std::vector<uint8_t>*>(data); }
    bool getKey(void*, InstanceHandle_t*, bool) override { return false; }
};

struct Target {
    std::string topic, type;
    uint32_t size;
    DataWriter* writer;
};

}  // namespace

int main(int argc, char** argv)
{
    if (argc < 6) {
        std::fprintf(stderr, "usage: fastdds_flood DOMAIN MEGABYTES SECONDS SEED TOPIC=TYPE=SIZE...\n");
        return 2;
    }
    const int domain = std::atoi(argv[1]);
    const double total = std::atof(argv[2]) * 1e6;
    const double seconds = std::atof(argv[3]);
    std::mt19937 rng(static_cast<unsigned>(std::atoi(argv[4])));

    DomainParticipantQos pqos;
    pqos.transport().use_builtin_transports = false;
    auto udp = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>();
    udp->interfaceWhiteList.push_back("127.0.0.1");
    pqos.transport().user_transports.push_back(udp);
    eprosima::fastrtps::rtps::Locator_t peer;
    eprosima::fastrtps::rtps::IPLocator::setIPv4(peer, 127, 0, 0, 1);
    pqos.wire_protocol().builtin.initialPeersList.push_back(peer);
    DomainParticipant* dp = DomainParticipantFactory::get_instance()->create_participant(domain, pqos);
    if (dp == nullptr) {
        std::fprintf(stderr, "no participant\n");
        return 1;
    }
    Publisher* publisher = dp->create_publisher(PUBLISHER_QOS_DEFAULT);
    DataWriterQos wq = DATAWRITER_QOS_DEFAULT;
    wq.reliability().kind = BEST_EFFORT_RELIABILITY_QOS;
    wq.durability().kind = VOLATILE_DURABILITY_QOS;
    wq.history().kind = KEEP_LAST_HISTORY_QOS;
    wq.history().depth = 1;
    std::vector<Target> targets;
    for (int i = 5; i < argc; ++i) {
        const std::string spec = argv[i];
        const auto a = spec.find('='), b = spec.rfind('=');
        Target t{spec.substr(0, a), spec.substr(a + 1, b - a - 1), static_cast<uint32_t>(std::atoi(spec.c_str() + b + 1)),
                 nullptr};
        TypeSupport type(new RawType(t.type));
        type.register_type(dp);
        Topic* topic = dp->create_topic(t.topic, t.type, TOPIC_QOS_DEFAULT);
        t.writer = publisher->create_datawriter(topic, wq);
        targets.push_back(t);
    }
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    for (const auto& t : targets) {
        PublicationMatchedStatus status;
        while (t.writer->get_publication_matched_status(status), status.current_count == 0) {
            if (std::chrono::steady_clock::now() > give_up) {
                std::printf("flood matched=0\n");
                return 0;
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(5));
        }
    }

    std::uniform_int_distribution<int> byte(0, 255), nonzero(1, 255), garbage_len(1, 2000), wrong_len(0, 400);
    const auto start = std::chrono::steady_clock::now();
    double sent = 0.0;
    long garbage = 0, wrong = 0;
    std::vector<uint8_t> sample;
    for (long k = 0; sent < total; ++k) {
        // pace: bytes sent so far never run ahead of total * elapsed / seconds
        const auto due = start + std::chrono::duration<double>(seconds * sent / total);
        std::this_thread::sleep_until(due);
        Target& t = targets[k % targets.size()];
        if (k % 2 == 0) {
            sample.resize(garbage_len(rng));
            for (auto& x : sample) {
                x = static_cast<uint8_t>(byte(rng));
            }
            sample[0] = static_cast<uint8_t>(nonzero(rng));
            ++garbage;
        } else {
            uint32_t n;
            do {
                n = static_cast<uint32_t>(wrong_len(rng));
            } while (n + 3 >= t.size && n <= t.size + 3);  // padded to 4, it must not pass for TYPE
            sample.assign({0, 1, 0, 0});
            for (uint32_t i = 0; i < n; ++i) {
                sample.push_back(static_cast<uint8_t>(byte(rng)));
            }
            ++wrong;
        }
        t.writer->write(&sample);
        sent += static_cast<double>(sample.size());
    }
    std::printf("flood matched=1 garbage=%ld wrong_layout=%ld bytes=%.0f\n", garbage, wrong, sent);
    std::fflush(stdout);
    DomainParticipantFactory::get_instance()->delete_participant(dp);
    return 0;
}
